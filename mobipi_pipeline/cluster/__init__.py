"""Scale-out: the servers of a distributed stack (PostgreSQL, Redis, an MLflow server, Celery workers) and the
Celery side of Dagster's step execution."""
