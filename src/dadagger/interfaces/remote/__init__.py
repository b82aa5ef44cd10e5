"""A person (or any program) as the expert: ``--expert remote`` queues each iteration's queries
in the run directory; ``dadagger serve RUN_DIR`` serves the labelling page and the JSON API.
"""
