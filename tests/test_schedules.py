"""The benchmark-rerun schedules: a tick evaluated as the daemon would, its run request valid for the job."""

import datetime as dt

import dagster as dg
import pytest

from mobipi_pipeline.definitions import defs
from mobipi_pipeline.schedules import benchmark_rerun, nightly_smoke, weekly_small


@pytest.mark.parametrize("schedule, profile, when", [
    (nightly_smoke, "smoke", dt.datetime(2026, 12, 21, 2, 0, tzinfo=dt.timezone.utc)),
    (weekly_small, "small", dt.datetime(2026, 12, 26, 3, 0, tzinfo=dt.timezone.utc)),  # a Saturday
])
def test_a_tick_requests_a_rerun_of_its_profile(schedule, profile, when):
    assert defs.get_schedule_def(schedule.name) is not None  # the code location serves it
    with dg.build_schedule_context(scheduled_execution_time=when) as ctx:
        data = schedule.evaluate_tick(ctx)
    (req,) = data.run_requests
    assert req.run_config["ops"]["rerun_profile"]["config"]["profile"] == profile
    assert schedule.job_name == benchmark_rerun.name
    # the request's config is one the job accepts (the daemon would launch it as is)
    assert dg.validate_run_config(benchmark_rerun, req.run_config)["ops"]["rerun_profile"]["config"] == {"profile": profile}
    assert schedule.default_status == dg.DefaultScheduleStatus.STOPPED  # on only when a user turns it on


def test_the_ticks_fall_when_the_crons_say():
    from dagster._utils.schedules import cron_string_iterator

    start = dt.datetime(2026, 12, 20, 12, 0, tzinfo=dt.timezone.utc).timestamp()
    nightly = cron_string_iterator(start, nightly_smoke.cron_schedule, "UTC")
    assert [next(nightly).strftime("%a %H:%M") for _ in range(2)] == ["Mon 02:00", "Tue 02:00"]
    weekly = cron_string_iterator(start, weekly_small.cron_schedule, "UTC")
    assert [next(weekly).strftime("%Y-%m-%d %a %H:%M") for _ in range(2)] == ["2026-12-26 Sat 03:00",
                                                                              "2027-01-02 Sat 03:00"]


def test_the_rerun_runs_the_main_job_in_a_process_of_its_own_profile(tmp_path, monkeypatch):
    """The rerun's op process loaded the asset graph at the UI's profile (smoke here), whose partitions lack
    small's; the main job it starts loads small's graph in a fresh process and its failure (a lake root that
    is a file) comes back as the step's, the child gone."""
    import multiprocessing as mp

    from mobipi_pipeline.errors import InputError
    from mobipi_pipeline.main_job import _Materializer
    from mobipi_pipeline.profiles import get_profile

    with pytest.raises(InputError, match="this process loaded the asset graph at profile smoke"):
        _Materializer(get_profile("small"))  # what running it in the op's own process would meet
    (tmp_path / "home").mkdir()
    (tmp_path / "lake").write_text("not a folder")
    monkeypatch.setenv("DAGSTER_HOME", str(tmp_path / "home"))
    monkeypatch.setenv("MOBIPI_DATA_LAKE", str(tmp_path / "lake"))
    monkeypatch.setenv("MOBIPI_PROFILE", "smoke")
    with dg.instance_for_test() as instance:
        result = benchmark_rerun.execute_in_process(
            run_config={"ops": {"rerun_profile": {"config": {"profile": "small"}}}}, instance=instance,
            raise_on_error=False)
    assert not result.success
    (failure,) = [e for e in result.all_events if e.is_step_failure]
    error, message = failure.step_failure_data.error, ""
    while error is not None:  # (Dagster wraps the op's exception: the StepFailed is its cause)
        message, error = message + error.message, error.cause
    assert "profile small:" in message and "asset graph" not in message, message
    assert str(tmp_path / "lake") in message, message
    assert not mp.active_children()
