"""The one compiled part of the harness: its per-step FMI calls (harness/calls.py says why). Required: the
C compiler and Python headers that build the FMUs' binary build it too."""
from setuptools import Extension, setup

setup(ext_modules=[Extension("hosmc._fmi_calls", ["harness/native/fmi_calls.c"])])
