"""UdpBridge's sources as a package: ``from hil.bridge_fmu import exobridge_protocol`` in the
master process (hil/peer.py, tests); inside the FMU the same file is the top-level
``exobridge_protocol``."""
