"""Where the shipped data lives: the problem library (``problems/``) and the Drake package
``rearrange_drake`` (``models/``).

A source checkout or editable install has both folders at the repository root, beside the
``rearrange_drake`` package; an installed wheel puts them under the install's data directory,
``<prefix>/share/rearrange_drake/`` (see ``pyproject.toml``'s data files).
"""

from __future__ import annotations

import os
import site
import sysconfig
from pathlib import Path

REPO_ROOT_CANDIDATE = Path(__file__).resolve().parents[2]
"""The folder above the ``rearrange_drake`` package (the repository root in a checkout)."""


def _share_dirs() -> list[Path]:
    """``<prefix>/share/rearrange_drake`` for the interpreter's and the user's install schemes."""
    data_dirs = [sysconfig.get_paths()["data"]]
    try:
        data_dirs.append(sysconfig.get_paths(f"{os.name}_user")["data"])
    except KeyError:  # pragma: no cover - platform without a user scheme
        pass
    if site.USER_BASE:
        data_dirs.append(site.USER_BASE)
    return [Path(d) / "share" / "rearrange_drake" for d in data_dirs]


def library_dir() -> Path:
    """The folder of the shipped problem library: ``$REARRANGE_PROBLEMS`` if set, else
    ``problems/`` of a checkout, else the installed copy."""
    env = os.environ.get("REARRANGE_PROBLEMS")
    if env:
        return Path(env)
    candidates = [REPO_ROOT_CANDIDATE / "problems"] + [d / "problems" for d in _share_dirs()]
    for candidate in candidates:
        if candidate.is_dir():
            return candidate
    return candidates[0]


def models_dir() -> Path:
    """The folder holding ``package.xml`` of the Drake package ``rearrange_drake`` (``models/``).

    Raises FileNotFoundError naming the folders searched when none has it.
    """
    candidates = [REPO_ROOT_CANDIDATE / "models"] + [d / "models" for d in _share_dirs()]
    for c in candidates:
        xml = c / "package.xml"
        if xml.is_file() and "<name>rearrange_drake</name>" in xml.read_text(encoding="utf-8"):
            return c
    raise FileNotFoundError(f"models/package.xml of package rearrange_drake not found "
                            f"(looked in {', '.join(map(str, candidates))})")


__all__ = ["library_dir", "models_dir"]
