"""The one compiled part of the harness: its per-step FMI calls (harness/calls.py says why). Optional:
without a C compiler the install goes on, and the harness calls the FMUs through ctypes instead."""
from setuptools import Extension, setup

setup(ext_modules=[Extension("hosmc._fmi_calls", ["harness/native/fmi_calls.c"], optional=True)])
