"""The Drake layer: the tabletop station, the arm and block models, LeafSystems, perception.

Built on the planar core (:mod:`rearrange_drake.core`), never the other way round.

- :mod:`.scenario` (the ``Scenario`` dataclass, loaded from YAML), :mod:`.station_spec` (the
  scenario and problem resolved once into SI numbers), :mod:`.station`
  (``MakeRearrangementStation``, simulated or over LCM);
- :mod:`.arm_model`, :mod:`.block_models`, :mod:`.tags` (models built through the plant API);
- :mod:`.systems` (LeafSystems: push controller, planner, plan player, and the diagram builder);
- :mod:`.perception` (AprilTag and ground-truth pose estimators).
"""
