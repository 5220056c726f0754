"""The ``mobipi`` command line: what a user does outside the Dagster UI. One module per command group
(``scenes``, ``demos``, ``scans``, ``policy``, ``search``, ``pipeline``, ``stack``), each with its parsers
(``add_parsers``) and its commands (``COMMANDS``); this module parses, checks what is cheap to check and
turns errors into one line.

Bad input (unknown task, scene, camera, profile; malformed files) prints one line naming the input and the
valid choices, exits with code 2 and writes nothing.
"""

from __future__ import annotations

import argparse
import os
import sys

from mobipi_pipeline.errors import InputError, StepFailed
from mobipi_pipeline.profiles import profile_choices


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse's own usage dump is noise here)
        print(f"mobipi: error: {message} (see 'mobipi --help')", file=sys.stderr)
        raise SystemExit(2)


def _add_profile(p):
    p.add_argument("--profile", default=None, help=f"run profile: {profile_choices()}; or $MOBIPI_PROFILE")


GROUPS = ("scenes", "demos", "scans", "policy", "search", "pipeline", "stack")


def _groups():
    import importlib

    return [importlib.import_module(f"mobipi_pipeline.cli.{g}") for g in GROUPS]


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="mobipi", description="Mobi-pi policy mobilization pipeline")
    _add_profile(ap)
    sub = ap.add_subparsers(dest="command", parser_class=_Parser)
    for group in _groups():
        group.add_parsers(sub, _Parser)
    return ap


# (command, action) -> (argument, is a folder): every output path is checked before any work starts
OUTPUTS = {("scene", "render"): ("out", False), ("scene", "write"): ("out", True),
           ("demos", "generate"): ("out", False), ("demos", "export-lerobot"): ("out_dir", True),
           ("scan", None): ("out", True), ("splat", "train"): ("out", True), ("splat", "render"): ("out", False),
           ("occupancy", None): ("out", True), ("policy", "train"): ("out", True), ("policy", "eval"): ("out", False),
           ("bank", "build"): ("out", False), ("search", None): ("map", False)}


def _check_outputs(args) -> None:
    from mobipi_pipeline.io.data_lake import check_writable

    spec = OUTPUTS.get((args.command, getattr(args, "action", None)))
    value = getattr(args, spec[0], None) if spec else None
    if value:
        check_writable(value, "--" + spec[0].replace("_", "-") if spec[0] != "out_dir" else "out_dir",
                       folder=spec[1])


def main(argv: list[str] | None = None) -> int:
    from mobipi_pipeline.process_control import terminate_interrupts

    ap = build_parser()
    args = ap.parse_args(argv)
    if argv is None:  # the command itself, not a call from Python: SIGTERM stops it as Ctrl-C does
        terminate_interrupts()
    try:
        from mobipi_pipeline.environment_check import check_environment
        from mobipi_pipeline.profiles import get_profile, profile_ref

        check_environment(servers=args.command in ("run", "materialize", "home"))
        if args.profile:
            os.environ["MOBIPI_PROFILE"] = profile_ref(get_profile(args.profile))
        elif os.environ.get("MOBIPI_PROFILE"):  # every command refuses an unknown one, not only those that read it
            try:
                get_profile()
            except InputError as e:
                raise InputError(f"MOBIPI_PROFILE: {e}") from None
        _check_outputs(args)
        commands = {name: fn for group in _groups() for name, fn in group.COMMANDS.items()}
        if args.command not in commands:
            ap.print_help()
            return 2
        return commands[args.command](args)
    except InputError as e:
        print(f"mobipi: error: {e}", file=sys.stderr)
        return 2
    except StepFailed as e:
        print(f"mobipi: {e}", file=sys.stderr)
        return 1
    except Exception as e:  # Dagster's check of the home's dagster.yaml against its schema: one line, not 87
        from mobipi_pipeline.io.storage_errors import storage_error_line

        refused = storage_error_line(e)  # a write the storage refused where no place caught it
        if refused is not None:
            print(f"mobipi: error: {refused}", file=sys.stderr)
            return 2
        if type(e).__name__ != "DagsterInvalidConfigError":
            raise
        lines = [line.strip() for line in str(e).splitlines() if line.strip().startswith("Error 1:")]
        first = (lines[0] if lines else str(e).splitlines()[0]).removeprefix("Error 1: ").split(" Expected:")[0]
        home = os.environ.get("DAGSTER_HOME", "the Dagster home")
        print(f"mobipi: error: {home}/dagster.yaml: {first}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        from mobipi_pipeline.process_control import stop_reason

        name, code = stop_reason()
        more = "; finished steps are kept (a rerun resumes), unfinished runs are marked failed" \
            if args.command in ("run", "materialize") else "; nothing was written"
        print(f"mobipi: stopped by {name}{more}", file=sys.stderr)
        return code

