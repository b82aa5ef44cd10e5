"""Where the package meets people and other tools: the command line (``cli``, ``flags``), the
labelling server and its queue (``remote``), and the metric sinks (TensorBoard, W&B)."""
