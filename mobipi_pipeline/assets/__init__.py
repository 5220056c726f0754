"""Dagster software-defined assets: thin wrappers (decode partition -> call library -> write -> metadata)."""
