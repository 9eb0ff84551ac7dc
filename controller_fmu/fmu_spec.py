"""Registration of the FuzzyPDController FMU with ``tools/build_fmus.py`` (read by its registry).

``files`` are shipped as pythonfmu project files in ``resources/`` (importable there): the pure
law, the fuzzy scheduler, the stepper (its compiled core or the Python twin) and the single
file of tuned values the parameter defaults come from; ``core``, the compiled core's source
and the library built from it (shipped too), its C enums checked field by field against
``layout``'s ``core_layout()`` before it is compiled;
``shared``, the modules of fmu_common/ shipped as ``fuzzypd_<module>.py`` (the slave base and
what the models share).
"""
FMUS = {
    "FuzzyPDController": dict(
        script="controller_fmu/FuzzyPDController.py",
        files=["controller_fmu/fuzzypd_model.py", "controller_fmu/fuzzypd_rules.py",
               "controller_fmu/fuzzypd_core.py", "controller_fmu/tuned_gains.toml"],
        prefix="fuzzypd", shared=("slave_base", "model_common"),
        core=("controller_fmu/fuzzypd_core.c", "controller_fmu/libfuzzypd_core.so"),
        layout="fuzzypd_core"),
}
