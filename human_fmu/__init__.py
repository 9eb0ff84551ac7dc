"""HumanMotion's sources as a package: ``from human_fmu import humanmotion_model`` in the
master process; inside the FMU the same file is the top-level ``humanmotion_model``."""
