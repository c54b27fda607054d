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


# ------------------------------------------------------------ the fast subset
# ``python -m pytest -m "not slow"`` leaves these out.  A test is slow when it took more than about
# 5 s on the shared 2-core machine (``--durations``, file by file, load average ~14; the figure is
# the measured call + setup time there), or when it needs a browser.  Fixtures that only slow tests
# use are then never built in the fast subset.
SLOW_TESTS = {
    # test_cli.py
    "test_cli.py::test_pseudo_tr9_dataset_2_tip_deflection",  # 26 s
    "test_cli.py::test_pseudo_writes_observations_that_identify_reads_back",  # 23 s
    # test_continuation.py
    "test_continuation.py::test_freeplay_branch_against_time_integration",  # 11 s
    # test_execution.py
    "test_execution.py::test_dask_local_cluster_matches_local_executor",  # 16 s
    "test_execution.py::test_local_executor_several_deaths_in_one_batch",  # 8.6 s
    # test_identify.py
    "test_identify.py::test_pidb_on_pseudo_data_brackets_the_truth",  # 58 s (the PIDB fixture)
    "test_identify.py::test_records_carry_what_the_viewer_needs",  # uses the PIDB fixture
    "test_identify.py::test_sigma_sensitivity_widens_with_sigma",  # uses the PIDB fixture
    "test_identify.py::test_dask_executor_gives_the_same_identification",  # 43 s
    "test_identify.py::test_resume_from_store_recomputes_nothing_and_executors_agree",  # 30 s
    "test_identify.py::test_select_models_ranks_candidates",  # 22 s
    "test_identify.py::test_cancel_keeps_finished_runs_and_records",  # 18 s
    "test_identify.py::test_cli_identify_writes_the_four_files",  # 9.5 s
}


def pytest_collection_modifyitems(config, items):
    slow = pytest.mark.slow
    for item in items:
        key = f"{item.path.name}::{item.originalname}"
        if key in SLOW_TESTS or item.get_closest_marker("browser") is not None:
            item.add_marker(slow)
