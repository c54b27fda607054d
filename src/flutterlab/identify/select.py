CANDIDATES = {}
class SelectionResult: pass
def select_models(*a, **k): raise NotImplementedError
