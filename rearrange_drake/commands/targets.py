"""What ``rearrange run`` and ``rearrange sim`` run: a scenario, or a problem in the default scenario."""

from __future__ import annotations

import json
from pathlib import Path

from ..core.errors import InputError


def load_target(target: str):
    """The Scenario for ``target``: a shipped scenario name (``smoke``, ``sorting-32``, ...), a
    scenario YAML file, or a problem (library name or problem file) in the default scenario.
    Raises InputError (one line naming the file and field) for anything else."""
    from ..core.files import read_yaml
    from ..core.problem_file import load_problem
    from ..robot.scenario import LoadScenario, resolve_scenario_path

    path = Path(target)
    if path.suffix in (".yaml", ".yml") or path.exists():
        if not path.is_file():
            raise InputError(target, "", "no such scenario or problem file")
        try:
            data = read_yaml(path)
        except InputError:
            data = None  # LoadScenario reports the file's error
        if isinstance(data, dict) and "blocks" in data and "workspace" in data:
            load_problem(str(path))  # a one-line error for a bad problem file
            return LoadScenario(data=json.dumps({"problem": str(path.resolve())}))
        return LoadScenario(filename=str(path))
    try:
        resolve_scenario_path(target)
    except InputError:
        try:
            load_problem(target)
        except InputError:
            from ..robot.scenario import scenarios_dir

            shipped = ", ".join(sorted(q.stem for q in scenarios_dir().glob("*.yaml")))
            raise InputError(target, "", f"no such scenario or problem (shipped scenarios: {shipped}; "
                                         f"`rearrange problems` lists the problems)") from None
        return LoadScenario(data=json.dumps({"problem": target}))
    return LoadScenario(filename=target)


def open_meshcat(option: str, quiet: bool):
    """A Drake Meshcat (its URL printed on stderr unless ``quiet``), or an InputError naming
    ``option`` when Meshcat cannot start (e.g. under ``DRAKE_ALLOW_NETWORK=none``)."""
    import sys

    from pydrake.geometry import Meshcat

    try:
        meshcat = Meshcat()
    except RuntimeError as exc:
        raise InputError("", option, " ".join(str(exc).split())) from None
    if not quiet:
        print(f"meshcat: {meshcat.web_url()}", file=sys.stderr, flush=True)
    return meshcat


__all__ = ["load_target", "open_meshcat"]
