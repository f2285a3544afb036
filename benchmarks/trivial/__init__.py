"""The benchmarks' trivial FMUs: out = in, as a plain pythonfmu slave and as a HosmcSlave."""
