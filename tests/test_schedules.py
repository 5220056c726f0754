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
