"""Hardware in the loop: the UdpBridge and VoltageReplay FMUs' sources and the board stand-in
(``hil/peer.py``)."""
