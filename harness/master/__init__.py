"""The master: the Execution, its slaves, the stepping algorithms, observers and manipulators."""
