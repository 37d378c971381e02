"""Puts this folder and, when the test is told the laid fork's folder, the harness's scripts on
the path (hymes_adapter.py imports the harness's `policy_adapter`)."""

from __future__ import annotations

import os
import sys

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, HERE)
_dir = os.environ.get("HYMES_ROBOMEMARENA_DIR")
if _dir:
    sys.path.insert(0, os.path.join(os.path.realpath(os.path.join(_dir, "outside")), "evaluation_benchmark", "scripts"))
