"""Experiments: sweeps (a grid of runs as data, run by a local or Ray backend) and their report.

>>> from dadagger.experiments import load_sweep
>>> [name for name, _ in load_sweep("smoke").runs][:2]
['dadagger-a0.2-s0', 'dadagger-a0.5-s0']
"""

from dadagger.experiments.sweep import Sweep, expand, list_presets, load_sweep, run_sweep

__all__ = ["Sweep", "expand", "list_presets", "load_sweep", "run_sweep"]
