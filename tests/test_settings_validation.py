"""Settings are checked where they are read, the same for the environment, a file and the command line:
finite, in range, known keys only, and the error names the field (README, "Settings")."""

from __future__ import annotations

from pathlib import Path

import pytest

from uavfdd.cli import main
from uavfdd.config import ConfigError
from uavfdd.settings import load_settings

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "logs" / "sample.tlog"


@pytest.mark.parametrize("env, field", [
    # what the issue saw switch detection off, exit 0 and no alert at all
    ({"UAVFDD_ALERTS_CONFIRM_S": "nan"}, "[alerts].confirm_s"),
    ({"UAVFDD_ALERTS_Z": "nan"}, "[alerts].z"),
    ({"UAVFDD_ESTIMATOR_AIRSPEED_FLOOR": "nan"}, "[estimator].airspeed_floor"),
    ({"UAVFDD_ESTIMATOR_BOGUS": "1"}, "UAVFDD_ESTIMATOR_BOGUS"),
    # every other component
    ({"UAVFDD_INGEST_MAX_AIRSPEED": "nan"}, "[ingest].max_airspeed"),
    ({"UAVFDD_INGEST_REBOOT_TOLERANCE_S": "-1"}, "[ingest].reboot_tolerance_s"),
    ({"UAVFDD_INGEST_OWN_SYSID": "300"}, "[ingest].own_sysid"),
    ({"UAVFDD_INGEST_RATES_HZ": "ATTITUDE:inf"}, "[ingest].rates_hz"),
    ({"UAVFDD_MONITOR_LINK_GAP_S": "inf"}, "[monitor].link_gap_s"),
    ({"UAVFDD_MONITOR_JOIN_TIMEOUT_S": "0"}, "[monitor].join_timeout_s"),
    ({"UAVFDD_MONITOR_WAIT_TIMEOUT_S": "-5"}, "[monitor].wait_timeout_s"),
    ({"UAVFDD_MONITOR_QUEUE_SIZE": "1.5"}, "UAVFDD_MONITOR_QUEUE_SIZE"),
    ({"UAVFDD_MONITOR_QUEUE_SIZE": "true"}, "UAVFDD_MONITOR_QUEUE_SIZE"),
    ({"UAVFDD_MCAP_FLUSH_INTERVAL_S": "nan"}, "[mcap].flush_interval_s"),
    ({"UAVFDD_MCAP_CHUNK_SIZE": "1e12"}, "[mcap].chunk_size"),
    ({"UAVFDD_ZENOH_ESTIMATE_DECIMATION": "0"}, "estimate_decimation"),
    ({"UAVFDD_ESTIMATOR_STUCK_TOL": "nan"}, "[estimator.stuck].tol"),
    ({"UAVFDD_ALERT_Z": "3"}, "UAVFDD_ALERT_Z"),  # a typo in the section
])
def test_a_bad_environment_variable_is_an_error_naming_it(env: dict[str, str], field: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_settings(None, {}, env)
    assert field in str(info.value)


@pytest.mark.parametrize("toml, field", [
    ("[alerts]\nconfirm_s = -3\n", "[alerts].confirm_s"),
    ("[alerts]\nconfirm_s = nan\n", "[alerts].confirm_s"),
    ("[ingest]\nmax_gyro = inf\n", "[ingest].max_gyro"),
    ("[monitor]\nqueue_size = 2.5\n", "[monitor].queue_size"),
    ("[monitor]\nspeed = true\n", "[monitor].speed"),
    ("[monitor]\nbogus = 1\n", "bogus"),
    ("[mcap]\nchunk_size = 10\n", "[mcap].chunk_size"),
    ("[estimator.heal]\nk = -1\n", "[estimator.heal].k"),
    ("[estimator.airspeed_hypothesis]\ngust_z = -1\n", ".gust_z"),
])
def test_a_bad_file_setting_is_an_error_naming_it(tmp_path: Path, toml: str, field: str) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text(toml)
    with pytest.raises(ConfigError) as info:
        load_settings(cfg, {}, {})
    assert field in str(info.value)


def test_good_values_from_each_source_are_taken() -> None:
    s = load_settings(None, {"monitor": {"wait_timeout_s": 30.0}},
                      {"UAVFDD_INGEST_SYSID": "3", "UAVFDD_MONITOR_QUEUE_SIZE": "8.0", "UAVFDD_REVIEW_DPI": "50"})
    assert s.ingest.sysid == 3 and s.monitor.queue_size == 8 and s.monitor.wait_timeout_s == 30.0
    assert load_settings(None, {}, {"UAVFDD_MONITOR_WAIT_TIMEOUT_S": "none"}).monitor.wait_timeout_s is None


@pytest.mark.parametrize("argv, env, field", [
    (["--link-gap", "nan"], {}, "[monitor].link_gap_s"),
    (["--queue", "0"], {}, "[monitor].queue_size"),
    ([], {"UAVFDD_ALERTS_CONFIRM_S": "nan"}, "[alerts].confirm_s"),
    ([], {"UAVFDD_ESTIMATOR_BOGUS": "1"}, "UAVFDD_ESTIMATOR_BOGUS"),
])
def test_the_command_line_exits_2_naming_the_field(argv: list[str], env: dict[str, str], field: str,
                                                   monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture) -> None:
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    rc = main(["monitor", str(SAMPLE), "--no-zenoh", "--mcap", "none", *argv])
    assert rc == 2
    assert field in capsys.readouterr().err
