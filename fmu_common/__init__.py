"""What every hosmc FMU ships (neither FMU owns it): the slave base, the parameter-spec type and its
validation, the adapter that the FMU's binary drives, and the binary's C source (binary/)."""
