"""Defaults shared by the engine, the CLI and the app (one place each).

``HARMONICS`` is the harmonic order H of harmonic balance used when none is given (thesis
§3.2: H = 5 resolves the rig's LCO to 1e-3 in amplitude); ``HARMONICS_BOUNDS`` the range a
widget or option offers (inclusive); per-model defaults (TR9 identifies at H = 8) live with the
model's identification settings.
"""

HARMONICS = 5
HARMONICS_BOUNDS = (1, 40)

__all__ = ["HARMONICS", "HARMONICS_BOUNDS"]
