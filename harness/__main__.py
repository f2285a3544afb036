import sys

try:
    from hosmc.cli import main
except KeyboardInterrupt:  # Ctrl-C while the command line itself is imported
    sys.exit(130)

sys.exit(main())
