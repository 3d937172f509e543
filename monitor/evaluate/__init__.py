"""Evaluation harnesses on the virtual bench, above the estimators they measure: the paper's
identification experiments (:mod:`.experiments`) and the diagnosis confusion table
(:mod:`.diagnosis`, ``make diagnose-eval``)."""
