"""The suite is sealed from the user's environment (tests/conftest.py): with ALGORITHMS_PLUGINS, HARNESS_EXTRA_CONF,
HARNESS_COMMIT and HARNESS_SEAL_KEY set to anything (a module that is not there, a user's own plugin, a folder that does
not exist, a user's conf folder that clashes with the shipped one), a test run collects, and each test and each
subprocess it starts sees none of them, unless the test sets one itself. Issue 34: with ALGORITHMS_PLUGINS naming a
missing module the suite stopped at collection (tests/test_cli.py builds the algorithm registry there)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from .conftest import USER_VARIABLES, clean_env

ROOT = Path(__file__).resolve().parents[1]

INNER = '''
import os
import subprocess
import sys

import algorithms
from harness import config as harness_config
from harness.provenance import git_commit

NAMES = sorted(algorithms.REGISTRY)  # at collection, as tests/test_cli.py does: the registry imports ALGORITHMS_PLUGINS
VARIABLES = %r


def test_only_the_shipped_algorithms():
    assert "user_algo" not in NAMES and "td3" in NAMES


def test_no_user_variable_in_a_test():
    assert [v for v in VARIABLES if v in os.environ] == []
    assert harness_config.conf_dirs() == (harness_config.CONF_DIR,)
    harness_config.load(["algo=td3", "env=Pendulum-v1"])  # no clash with the user's algo/td3.yaml


def test_nor_in_a_subprocess():
    code = "import os; print([v for v in %%r if v in os.environ])" %% (VARIABLES,)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_a_test_sets_what_it_needs(monkeypatch):
    monkeypatch.setenv("HARNESS_COMMIT", "abc123")
    assert os.environ["HARNESS_COMMIT"] == "abc123"


def test_one_set_by_hand_does_not_outlive_its_test():
    os.environ["HARNESS_EXTRA_CONF"] = "/set/by/hand"


def test_the_next_test_starts_clean():
    assert [v for v in VARIABLES if v in os.environ] == []
'''

PLUGIN = '''
import algorithms
from algorithms.td3 import TD3


class UserAlgo(TD3):
    name = "user_algo"


algorithms.register(UserAlgo)
'''


def test_a_test_run_is_sealed_from_the_users_variables(tmp_path):
    """Two test runs of their own, side by side: one with every variable naming what is not there, one with a user's
    own plugin (it registers `user_algo`) and a conf folder whose algo/td3.yaml clashes with the shipped one."""
    (tmp_path / "conftest.py").write_text('pytest_plugins = ["tests.conftest"]\n')
    (tmp_path / "test_inner.py").write_text(INNER % (USER_VARIABLES,))
    code = tmp_path / "code"
    code.mkdir()
    (code / "user_plugin.py").write_text(PLUGIN)
    conf = tmp_path / "user_conf"
    (conf / "algo").mkdir(parents=True)
    (conf / "algo" / "td3.yaml").write_text("name: td3\nhidden: [3]\n")  # clashes with the shipped one: refused if read
    users = {"missing": {"ALGORITHMS_PLUGINS": "nonexistent_mod", "HARNESS_EXTRA_CONF": "/nonexistent",
                         "HARNESS_COMMIT": "deadbeef", "HARNESS_SEAL_KEY": "the-users-key"},
             "own": {"ALGORITHMS_PLUGINS": "user_plugin", "HARNESS_EXTRA_CONF": str(conf), "HARNESS_COMMIT": "cafe",
                     "HARNESS_SEAL_KEY": "another-key"}}
    runs = {}
    for kind, user in users.items():
        assert set(user) == set(USER_VARIABLES)
        runs[kind] = subprocess.Popen([sys.executable, "-m", "pytest", "-q", "-p", "no:randomly", "-p", "no:cacheprovider",
                                       "test_inner.py"], cwd=tmp_path, env=clean_env(PYTHONPATH=f"{ROOT}:{code}", **user),
                                      stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    for kind, proc in runs.items():
        out, _ = proc.communicate(timeout=300)
        assert proc.returncode == 0 and "6 passed" in out, f"{kind}: {out}"


def test_clean_env_keeps_platform_variables(monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "egl")
    monkeypatch.setenv("HARNESS_COMMIT", "set-by-this-test")
    env = clean_env(EXTRA="1")
    assert env["MUJOCO_GL"] == "egl" and env["EXTRA"] == "1" and not set(USER_VARIABLES) & set(env)
