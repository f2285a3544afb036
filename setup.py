"""The one compiled part of the harness: its per-step FMI calls (harness/master/calls.py says why). Required: the
C compiler and Python headers that build the FMUs' binary build it too."""
from setuptools import Extension, setup

setup(ext_modules=[Extension("hosmc.master._fmi_calls", ["harness/master/fmi_calls.c"])])
