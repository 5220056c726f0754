"""Storage helpers shared by the library and the Dagster layer."""
