"""What a run keeps on disk: the labels' segment store (``data``), the run directory and its
committed state (``rundir``, ``runstate``), atomic writes, verification and export."""
