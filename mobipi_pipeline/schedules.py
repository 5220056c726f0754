"""Scheduled benchmark reruns: nightly at the smoke profile, weekly at the small profile. Each schedule launches
one run of ``benchmark_rerun``, whose op runs the main job (``main_job.run_profile``) for its profile; the
report flags results that moved beyond noise since the previous rerun."""

import dagster as dg


class RerunConfig(dg.Config):
    profile: str = "smoke"


@dg.op(description="Materialise every asset of a profile that is not up to date (the `mobipi run` main job).")
def rerun_profile(context: dg.OpExecutionContext, config: RerunConfig) -> dict:
    from mobipi_pipeline.main_job import run_profile_fresh

    # in a fresh process: this one loaded the asset graph (partitions, code versions) at the UI's profile
    return run_profile_fresh(config.profile, printer=context.log.info)


@dg.job(description="Rerun the benchmark for one profile (see the nightly and weekly schedules).")
def benchmark_rerun():
    rerun_profile()


def _schedule(name: str, cron: str, profile: str) -> dg.ScheduleDefinition:
    return dg.ScheduleDefinition(name=name, cron_schedule=cron, job=benchmark_rerun, execution_timezone="UTC",
                                 run_config={"ops": {"rerun_profile": {"config": {"profile": profile}}}},
                                 default_status=dg.DefaultScheduleStatus.STOPPED,
                                 description=f"benchmark rerun at the {profile} profile")


nightly_smoke = _schedule("nightly_smoke_benchmark", "0 2 * * *", "smoke")
weekly_small = _schedule("weekly_small_benchmark", "0 3 * * 6", "small")
