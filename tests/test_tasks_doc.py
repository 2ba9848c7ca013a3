"""docs/tasks.md quotes tools/tasks_noise.py: the quoted table must be what the script prints today."""
from __future__ import annotations

import subprocess
import sys

import pytest
from conftest import ROOT


@pytest.mark.slow
def test_the_averaging_table_is_what_the_script_prints():
    out = subprocess.run([sys.executable, str(ROOT / "tools/tasks_noise.py"), "--markdown"], capture_output=True,
                         text=True, timeout=300, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    doc = (ROOT / "docs/tasks.md").read_text()
    quoted = doc.split("<!-- tasks_noise begin -->\n", 1)[1].split("<!-- tasks_noise end -->", 1)[0]
    assert quoted.strip() == out.stdout.strip(), "rerun: python tools/tasks_noise.py --markdown"
