"""Messages of failed FMU calls (cosim/core/fmu.py, the FMUCallError it raises): pythonfmu's
wrapper reduced to one line; who failed, when and why."""
from cosim.core.errors import FMUCallError
from cosim.core.fmu import clean_message


# ----------------------------------------------------------------------------- messages
def test_pythonfmus_fatal_wrapper_is_reduced_to_one_line():
    raw = ("Fatal py exception encountered: [exitInitializationMode] PyObject_CallMethod\n"
           "ParameterError('parameter m_load = -1.0 kg is not physical: it must be >= 0')")
    assert clean_message(raw) == ("ParameterError: parameter m_load = -1.0 kg is not "
                                  "physical: it must be >= 0")
    assert clean_message("plant: input shoulder.U = nan V is not finite") == \
        "plant: input shoulder.U = nan V is not finite"


def test_fmu_call_error_says_who_when_and_why():
    err = FMUCallError("plant", "fmi2DoStep", 2, 1.5, "input shoulder.U = nan V",
                       " (doStep from 1.5 s to 1.501 s)")
    assert str(err) == ("instance 'plant' failed at t = 1.5 s (doStep from 1.5 s to 1.501 s): "
                        "fmi2DoStep returned fmi2Discard: input shoulder.U = nan V")
