"""SafetySupervisor's sources as a package: ``from supervisor_fmu import safetysupervisor_model``
in the master process. Inside the FMU the same file is the top-level module
``safetysupervisor_model`` (pythonfmu imports it from the FMU's resources), a name the
package-qualified one never collides with."""
