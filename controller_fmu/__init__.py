"""FuzzyPDController's sources as a package: ``from controller_fmu import fuzzypd_model`` in
the master process; inside the FMU the same files are the top-level ``fuzzypd_model`` and
``fuzzypd_rules`` (pythonfmu imports them from the FMU's resources)."""
