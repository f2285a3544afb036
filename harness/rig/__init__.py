"""The hardware-in-the-loop rig: the controller FMU against a bench over UDP at a fixed period (`hosmc rig`), a
plant FMU served as such a bench (`hosmc rig-plant`), and a fault-injecting relay to try the fail-safe between
them (`python -m hosmc.rig.proxy`). One rig file describes both sides (config.py)."""
