"""The live view of a run (``cosim/run.py ... --live``): :mod:`cosim.live.feed` on the stepping
side (decimated samples into a shared ring, never blocking), :mod:`cosim.live.server` the
Bokeh server in a process of its own that plots them in the browser."""
