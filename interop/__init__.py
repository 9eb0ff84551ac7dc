"""Interoperability checks: our FMUs and our system in tools other than our own master.

See ``interop/README.md``.
"""
