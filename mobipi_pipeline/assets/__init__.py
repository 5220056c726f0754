"""Dagster software-defined assets: thin wrappers (decode partition -> call library -> write -> metadata)."""

import warnings

import dagster as dg

# the graph uses partitioned asset checks and a multi-to-single partition mapping, which Dagster marks preview /
# beta: one warning block per definition and process (each main-job worker) that says nothing to a user
warnings.filterwarnings("ignore", category=dg.PreviewWarning)
warnings.filterwarnings("ignore", category=dg.BetaWarning)
