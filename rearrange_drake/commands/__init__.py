"""Subcommands of ``rearrange`` that live in their own modules.

Each module defines ``register(subparsers)``, which adds its parser and sets
``func`` to a callable taking the parsed arguments and returning an exit code.
Modules import heavy dependencies (Drake, OpenCV, Ray) inside ``func``, not at
import time, so ``rearrange plan`` stays quick to start.
"""

MODULES = ("bench", "report", "estimate", "sim", "run", "calibrate")
