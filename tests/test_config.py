"""Bad input fails at start with the field and what is allowed."""

import pytest
from conftest import compose_config, run_config
from hydra.errors import ConfigCompositionException, MissingConfigException


@pytest.mark.parametrize("overrides,match", [
    (["duration_h=-1"], "duration_h: must be > 0"),
    (["faults=single", "duration_h=2", "faults.onset_s=9000"], r"faults.onset_s: .*allowed: 0 <= onset_s"),
    (["faults=single", "faults.sensor=gyro3_x"], r"faults.sensor: unknown sensor 'gyro3_x'; allowed: gyro1_x"),
    (["faults=paper_mc", "duration_h=24"], r"faults.onset_window_h"),
    (["dtype=float16"], "dtype: 'float16'; allowed: float64, float32"),
    (["fidelity=hifi"], "fidelity: 'hifi'; allowed: error_state, strapdown"),
    (["fidelity=strapdown", "sim.imu_rate_hz=75"], r"sim.imu_rate_hz: 75; allowed: an even number"),
    (["+imu.colour=red"], r"imu.colour: unknown key; allowed:"),
    (["filter.variant=ukf"], "filter.variant: 'ukf'; allowed: kf, stf, rnstf"),
    (["store.every_s=1.5"], "store.every_s"),
    (["trajectory.latitude_deg=89"], "trajectory.latitude_deg"),
    (["n_trajectories=0"], "n_trajectories"),
])
def test_bad_values_name_the_field(overrides, match):
    with pytest.raises(ValueError, match=match):
        run_config(*overrides)


def test_unknown_preset_lists_the_allowed_ones():
    with pytest.raises((MissingConfigException, ConfigCompositionException)) as e:
        compose_config("imu=navy_grade")
    assert "imu" in str(e.value) and "paper" in str(e.value) and "marine_fog" in str(e.value)


@pytest.mark.parametrize("experiment", ["paper_table2", "paper_fig5", "fault_free", "quick"])
def test_every_experiment_composes_and_validates(experiment):
    rc = run_config(f"experiment={experiment}")
    assert rc.n_trajectories > 0


def test_performance_knobs_do_not_change_the_data_hash():
    a = run_config("batch_size=7", "threads=1")
    b = run_config("batch_size=512")
    c = run_config("seed=3")
    assert a.data_hash() == b.data_hash() != c.data_hash()


@pytest.mark.parametrize("experiment", ["paper_table2", "paper_fig5", "fault_free", "observability", "quick"])
def test_cfg_job_prints_the_resolved_config(experiment):
    import subprocess
    import sys
    out = subprocess.run([sys.executable, "-m", "drinsgen", f"experiment={experiment}", "--cfg", "job"],
                         capture_output=True, text=True, check=True, timeout=120)
    assert "n_trajectories:" in out.stdout and "faults:" in out.stdout
