"""The learner: the policy networks (``policies``), the learner that acts and scores with them
and codes actions (``model``), and its fit on the aggregated dataset (``training``)."""
