"""The planar core: problems and goals, the push surrogates, the planners, plan files, pictures.

Nothing here imports pydrake (``tests/test_layout.py`` checks it in a fresh interpreter), so the
core is quick to import and usable without a robot. The Drake layer,
:mod:`rearrange_drake.robot`, builds on it; the core never imports the robot layer.

- :mod:`.problem` (model), :mod:`.problem_file` (YAML parser and validator), :mod:`.initial_states`
  (random and packed starts, state checks), :mod:`.goal_groups` (goals resolved against a state),
  :mod:`.goals` (distance functions, TERMINAL);
- :mod:`.surrogate` (push engines: the interface and push statuses, the quasi-static numba
  surrogate, Box2D, the engines by name);
- :mod:`.planning` (push sampling, epsilon-greedy policy, ILS, the ``Planner`` facade);
- :mod:`.plan_io` (plan files), :mod:`.render` (pictures), :mod:`.library`, :mod:`.words`,
  :mod:`.font` (the problem library and word problems), :mod:`.data_paths`, :mod:`.files`
  (YAML reading, atomic writes), :mod:`.colors`, :mod:`.errors`, :mod:`.geometry` (rectangles,
  angle wrapping), :mod:`.jit` (numba's ``njit`` with a cache keyed by all the kernel sources).
"""
