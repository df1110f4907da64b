"""Configuration plumbing shared by every room and the launch layer: the one error type for an
invalid configuration value (errors.py), the typed readers of plain config values that raise
it, naming the key (readers.py), and the writes of a run's files that never follow a symbolic
link (safe_files.py). It imports nothing of the project, so any room may import it
without depending on another room or on the launch wiring."""
