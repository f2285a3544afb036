"""The bounds a study keeps so that it never waits for ever (light: the command line reads them for --help)."""

RUN_TIMEOUT_S = 1800.0  # a run still going after this long is killed with its worker and recorded as timed out
MAX_RUNS = 10 ** 6  # runs in one study (a sweep is expanded, and journalled, whole)
NO_WORKER_WAIT_S = 120.0  # a cluster left without workers this long: the runs not done are recorded as failed
