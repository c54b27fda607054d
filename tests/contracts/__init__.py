"""Contract tests: every registered sampler, stability method and surrogate (and a user-written one
of each kind) runs through the same checks, as scikit-learn's ``check_estimator``."""
