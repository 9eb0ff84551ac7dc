"""The errors the studies share (cosim/studies/errors.py): one class, imported by the batch and
the sweep alike, refused with exit status 2."""
import pytest

from cosim.core.errors import ScenarioError
from cosim.studies import batch, sweep, tune
from cosim.studies.errors import SweepError


def test_one_sweep_error_for_the_batch_the_sweep_and_the_tuning():
    assert sweep.SweepError is SweepError
    assert issubclass(SweepError, ScenarioError) and SweepError("x").exit_status == 2
    assert issubclass(tune.TuneError, SweepError)


def test_a_runs_table_that_is_not_one_is_refused_with_the_shared_error(tmp_path):
    path = tmp_path / "runs.csv"
    path.write_text("time,x\n0,1\n")
    with pytest.raises(SweepError, match=r"runs\.csv"):
        batch.read_runs(path)
