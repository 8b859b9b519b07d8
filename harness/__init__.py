"""Reproduction harness for Multi-TD3: configs, trials, runs on disk, reports."""
