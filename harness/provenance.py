"""What a run records about where it came from: commit, versions, machine, device."""

from __future__ import annotations

import importlib.metadata
import os
import platform
import subprocess
from pathlib import Path

PACKAGES = ("torch", "numpy", "gymnasium", "pybullet", "pybullet_envs_gymnasium", "mujoco", "hydra-core",
            "omegaconf", "joblib", "optuna", "pandas", "matplotlib", "stable-baselines3")


def git_commit() -> str:
    """HEAD of the checkout the harness runs from, with `+dirty` when tracked files outside `reports/` differ from it
    (the committed results under `reports/` are outputs: regenerating them does not change the code that ran)."""
    root = Path(__file__).resolve().parent.parent
    try:
        git = lambda *args: subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, timeout=10, check=True).stdout.strip()
        commit = git("rev-parse", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no", "--", ".", ":(exclude)reports")
        return commit + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return os.environ.get("HARNESS_COMMIT", "unknown")


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine(device: str) -> dict[str, str | int]:
    info: dict[str, str | int] = {"host_cpu": cpu_model(), "cores": os.cpu_count() or 0, "platform": platform.platform(), "device": device}
    if device.startswith("cuda"):
        import torch

        info["gpu"] = torch.cuda.get_device_name(torch.device(device))
    return info
