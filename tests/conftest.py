"""Shared fixtures: continued branches are computed once per session (they are pure values)."""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import pytest  # noqa: E402

from flutterlab import get_model  # noqa: E402
from flutterlab.continuation import Continuation  # noqa: E402


@pytest.fixture(scope="session")
def rig():
    return get_model("rig-cfg1-lee")


@pytest.fixture(scope="session")
def rig_h8(rig):
    """rig-cfg1-lee (Ka2 = 750.67, Ka3 = 5007.38) continued at H = 8 to 22 m/s with Hill stability."""
    cont = Continuation(rig, 8, "hill", v_max=22.0)
    cont.run()
    return cont
