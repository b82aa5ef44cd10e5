"""The threshold rule's cut for a screen: the pooled (1 - alpha) quantile of the disagreement
scores a sweep's runs recorded (every iteration, every run), so that over the screen it selects
about an alpha share. Chosen after looking at the runs' scores (the screen's own states).

    python results/screen/threshold.py runs/screen-hc 0.1
"""

import sys
from pathlib import Path

import numpy as np

sweep, alpha = Path(sys.argv[1]), float(sys.argv[2])
scores = np.concatenate([np.load(p) for p in sorted(sweep.glob("runs/*/arrays/scores_*.npy"))])
print(f"{np.quantile(scores, 1 - alpha):.3g}")
