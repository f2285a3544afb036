"""Other tools: SSP export and the libcosim engine."""
