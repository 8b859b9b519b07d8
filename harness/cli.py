"""What every command line of the harness shares: argparse that reports a usage error as one line."""

from __future__ import annotations

import argparse

from algorithms.config import ConfigError


class OneLineParser(argparse.ArgumentParser):
    """argparse whose usage errors are one `ConfigError` line (key, value, what is allowed), not a usage block."""

    def error(self, message: str):
        raise ConfigError(f"{self.prog}: {message}; see {self.prog} --help")
