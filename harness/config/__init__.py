"""Configuration: scenario files, the built-in catalogue of FMUs and scenarios, TOML writing."""
