"""A plugin (ALGORITHMS_PLUGINS) that raises at import is refused in one line naming its file and line (issue 34)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("source,error", [
    ("import algorithms\nundefined_name\n", "raised NameError (name 'undefined_name' is not defined) at {path}, line 2"),
    ("def f(:\n    pass\n", "raised SyntaxError (invalid syntax (broken_plugin.py, line 1)) at {path}, line 1"),
    ("raise RuntimeError('boom')\n", "raised RuntimeError (boom) at {path}, line 1"),
])
def test_a_plugin_that_raises_at_import_is_one_line_naming_the_file_and_line(tmp_path, source, error):
    (tmp_path / "broken_plugin.py").write_text(source)
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}:{REPO}", "ALGORITHMS_PLUGINS": "broken_plugin"}
    proc = subprocess.run([sys.executable, "-m", "harness", "train", "budget=smoke", "--cfg"], env=env, cwd=REPO,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and proc.stdout == "" and proc.stderr.count("\n") == 1, proc.stderr
    assert proc.stderr.startswith("error: ALGORITHMS_PLUGINS='broken_plugin': importing 'broken_plugin' "), proc.stderr
    assert error.format(path=tmp_path / "broken_plugin.py") in proc.stderr, proc.stderr


def test_a_plugin_that_is_not_there_still_says_put_it_on_the_path(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(REPO), "ALGORITHMS_PLUGINS": "no_such_plugin_module"}
    proc = subprocess.run([sys.executable, "-m", "harness", "train", "budget=smoke", "--cfg"], env=env, cwd=REPO,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "cannot import 'no_such_plugin_module'" in proc.stderr and "PYTHONPATH" in proc.stderr
