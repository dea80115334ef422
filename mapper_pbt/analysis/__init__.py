"""The analysis layer: the data shaping the notebooks in ``analysis/`` and ``mapper-pbt report`` import."""
