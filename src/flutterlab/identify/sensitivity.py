class SigmaSensitivity: pass
def sigma_sensitivity(*a, **k): raise NotImplementedError
