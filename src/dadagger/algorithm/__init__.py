"""The algorithm: the interactive loop (``loop``) and the steps it is made of: roll-outs, the
disagreement scores, the query rules and their selection, the labelling, evaluation and seeds."""
