"""numba's on-disk cache of the core's kernels goes stale when a module they inline changes."""

import subprocess
import sys
from pathlib import Path

from rearrange_drake.core import jit
from rearrange_drake.core.surrogate import kernels

REPO = Path(__file__).resolve().parents[1]


def _write_package(root: Path, helper_value: int, *, grouped: bool) -> None:
    pkg = root / "cachepkg"
    pkg.mkdir(exist_ok=True)
    install = "from rearrange_drake.core.jit import install\ninstall(__import__('pathlib').Path(__file__).parent)\n"
    (pkg / "__init__.py").write_text(install if grouped else "")
    (pkg / "helper.py").write_text(
        f"from numba import njit\n\n@njit(cache=True, inline='always')\ndef value():\n    return {helper_value}\n"
    )
    (pkg / "user.py").write_text(
        "from numba import njit\n\nfrom .helper import value\n\n@njit(cache=True)\ndef twice():\n    return 2 * value()\n"
    )


def _run(root: Path) -> int:
    code = "from cachepkg.user import twice; print(twice())"
    env = {"PYTHONPATH": f"{root}:{REPO}", "PATH": "/usr/bin:/bin"}
    out = subprocess.run([sys.executable, "-c", code], cwd=root, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return int(out.stdout.split()[-1])


def test_an_edit_to_an_inlined_module_recompiles_its_users(tmp_path):
    _write_package(tmp_path, 1, grouped=True)
    assert _run(tmp_path) == 2
    _write_package(tmp_path, 5, grouped=True)  # only helper.py changes
    assert _run(tmp_path) == 10


def test_without_the_locator_numba_reuses_the_stale_kernel(tmp_path):
    # What the locator fixes: numba alone checks only user.py, so the old helper stays compiled in.
    _write_package(tmp_path, 1, grouped=False)
    assert _run(tmp_path) == 2
    _write_package(tmp_path, 5, grouped=False)
    assert _run(tmp_path) == 2


def test_the_rollout_kernels_stamp_covers_the_cost_code_they_inline():
    names = {p.relative_to(jit.CORE_DIR).as_posix() for p in jit.kernel_sources()}
    assert {"goals.py", "geometry.py", "detours.py", "surrogate/kernels.py", "surrogate/base.py"} <= names
    assert "render.py" not in names and "plan_io.py" not in names
    locator = kernels.push_rollout._cache._impl._locator
    assert type(locator).__name__ == "GroupStampLocator"
    assert locator.get_source_stamp()[1] == jit.sources_stamp(jit.kernel_sources())


def test_the_stamp_changes_with_any_covered_file(tmp_path):
    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text("x = 1\n")
    b.write_text("y = 1\n")
    before = jit.sources_stamp([a, b])
    b.write_text("y = 22\n")
    assert jit.sources_stamp([a, b]) != before
