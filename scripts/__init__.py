"""Development scripts, not part of the installed package: the speed benchmarks, the soak check
and the SAC experts' training. Run them from the repository's root, e.g. ``python -m
scripts.bench --json``; ``refresh-constraints.sh`` re-pins ``constraints.txt``."""
