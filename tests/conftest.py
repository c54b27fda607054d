"""Shared fixtures: continued branches are computed once per pytest-xdist worker (they are pure values)."""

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
    # test_identify_arclength.py
    "test_identify_arclength.py::test_tr9_arclength_smoke",  # 75 s
    "test_identify_arclength.py::test_arclength_identification_runs_end_to_end",  # 48 s
    # test_inference.py (the first three build module fixtures of several sampler runs)
    "test_inference.py::test_tmcmc_evidence_bias_spread_budget",  # 9 s setup
    "test_inference.py::test_smc_evidence_and_means",  # 5 s setup
    "test_inference.py::test_mcmc_posterior",  # 5.5 s + 3.9 s
    "test_inference.py::test_smc_with_importance_stage_meets_bar",  # 4.1 s
    # test_tiltrotor_continuation.py (the whirl fixture takes 6.8 s; the fast subset keeps the H = 8 branch tests)
    "test_tiltrotor_continuation.py::test_two_runs_are_identical",  # 3.4 s (a second continuation)
    "test_tiltrotor_continuation.py::test_stable_lcos_match_time_integration",  # 11 s + 9 s
    "test_tiltrotor_continuation.py::test_hill_and_koopman_multipliers_against_time_domain_monodromy",  # 10.6 s
    "test_tiltrotor_continuation.py::test_harmonic_convergence_of_fold_and_amplitude",  # 3.3 s
    "test_tiltrotor_continuation.py::test_whirl_branch_from_the_second_hopf_point",  # 6.8 s setup
    "test_tiltrotor_continuation.py::test_whirl_stable_lcos_match_time_integration",  # 4.7 s + 3.7 s
    "test_tiltrotor_continuation.py::test_whirl_multipliers_against_time_domain_monodromy",  # 8.4 s
    "test_tiltrotor_continuation.py::test_whirl_branch_passes_three_folds",  # 3.6 s
    "test_tiltrotor_continuation.py::test_whirl_branch_at_h20",  # 8.6 s
    # test_tiltrotor_identify.py (the two_runs fixture takes 7.4 s)
    "test_tiltrotor_identify.py::test_resampled_runs_line_up",
    "test_tiltrotor_identify.py::test_resample_branches_share_one_metric",
    "test_tiltrotor_identify.py::test_tip_deflection_is_semispan_times_q1",
    "test_tiltrotor_identify.py::test_pseudo_data_on_a_tr9_branch",
    "test_tiltrotor_identify.py::test_tr9_pseudo_datasets",  # 10.3 s
    # test_ui.py (the small_idb fixture takes 11 s)
    "test_ui.py::test_identify_viewer_runs_a_small_idb",
    "test_ui.py::test_iteration_viewer_steps_through_records",
    "test_ui.py::test_opening_bad_records_is_refused_and_keeps_the_iterations",
    "test_ui.py::test_selection_viewer_ranks_candidates",  # 10 s
    "test_ui.py::test_flutterlab_serve_reports_a_taken_port",  # 6 s
    "test_ui.py::test_tr9_pseudo_data_load_in_the_background_and_a_run_waits_for_them",  # 6 s
    # test_notebooks.py (a kernel per notebook; one server for the app and the notebooks)
    "test_notebooks.py::test_notebook_runs_headless",  # 13-75 s each
    "test_notebooks.py::test_panel_serve_app_and_notebooks",  # 250 s
}


def pytest_collection_modifyitems(config, items):
    slow = pytest.mark.slow
    for item in items:
        key = f"{item.path.name}::{item.originalname}"
        if key in SLOW_TESTS or item.get_closest_marker("browser") is not None:
            item.add_marker(slow)
