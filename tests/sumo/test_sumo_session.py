"""SumoSession / SumoOptions: start, step, close, one-line start errors, no SUMO_HOME."""

from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from sumo_formation.errors import FormationError
from sumo_formation.sumo import SumoError, SumoStartError, SumoStepError
from sumo_formation.sumo.session import SumoSession, sumo_binary, sumo_error_line, sumo_home
from sumo_formation.sumo.settings import OUTPUT_FILES, SumoOptions
from sumo_formation.sumo.traffic import per_lane_flows, write_routes
from sumo_testnet import straight_net  # noqa: F401  (pytest fixture)

ROOT = Path(__file__).resolve().parents[2]


def test_options_validate_and_render(tmp_path):
    o = SumoOptions(step_length_s=0.05, seed=7, lateral_resolution_m=0.8, end_s=10.0,
                    collision_action="remove", ssm_measures=("TTC", "DRAC"), ssm_ttc_s=2.5,
                    fcd_all_vehicles=False, extra_args=["--lanechange.duration", "2"])
    a = o.to_args(tmp_path)
    pairs = dict(zip(a[::2], a[1::2]))
    assert pairs["--step-length"] == "0.05" and pairs["--seed"] == "7"
    assert pairs["--lateral-resolution"] == "0.8" and pairs["--end"] == "10"
    assert pairs["--collision.action"] == "remove"
    assert pairs["--collision.mingap-factor"] == "0"
    assert pairs["--time-to-teleport"] == "-1"
    assert pairs["--device.ssm.measures"] == "TTC DRAC"
    assert pairs["--device.ssm.thresholds"] == "2.5 3"
    assert pairs["--device.fcd.probability"] == "0"
    assert pairs["--precision"] == "4"
    assert pairs["--fcd-output"] == str((tmp_path / "fcd.xml").resolve())
    assert a[-2:] == ["--lanechange.duration", "2"]
    # extra_args under the policy of sumo/options.py: written --long-name value, a
    # relative output inside out_dir; what a field sets is refused (ValueError below)
    b = SumoOptions(extra_args=("--step-method.ballistic", "true", "--summary", "s.xml"))
    assert b.to_args(tmp_path)[-4:] == ["--step-method.ballistic", "true", "--summary-output",
                                        str((tmp_path / "s.xml").resolve())]
    assert "--lateral-resolution" not in SumoOptions().to_args(tmp_path)
    for bad in (dict(step_length_s=0), dict(step_length_s=0.00015), dict(collision_action="x"),
                dict(ssm_measures=("TTC", "XYZ")), dict(end_s=-1.0), dict(ssm_probability=2),
                dict(extra_args="--foo"), dict(extra_args=("--step-length", "1")),
                dict(extra_args=("--precision", "6")), dict(extra_args=("--bogus-option", "1")),
                dict(no_warnings=True, extra_args=("-W",))):
        with pytest.raises(ValueError):
            SumoOptions(**bad)


def test_error_line_joins_continuations():
    text = ("Warning: something\nError: On processing option '--bogus':\n"
            " No option with the name 'bogus' exists.\nError: second\n")
    assert sumo_error_line(text) == ("On processing option '--bogus': No option with the "
                                     "name 'bogus' exists.")
    assert sumo_error_line("Warning: only\n") is None


def test_errors_are_project_errors():
    assert issubclass(SumoStartError, SumoError) and issubclass(SumoStepError, SumoError)
    assert issubclass(SumoError, FormationError)


def test_binaries_come_from_the_sumo_package():
    assert sumo_binary("sumo").is_file() and sumo_binary("netconvert").is_file()
    assert sumo_binary("sumo").parent == sumo_home() / "bin"
    with pytest.raises(SumoStartError):
        sumo_binary("no-such-tool")


@pytest.fixture()
def routes(tmp_path, straight_net):
    return write_routes(tmp_path / "r.rou.xml", straight_net.route, per_lane_flows(900, 4),
                        end_s=60.0)


@pytest.mark.sumo
def test_steps_time_and_outputs(tmp_path, straight_net, routes):
    out = tmp_path / "out"
    with SumoSession(straight_net.path, [routes], [], SumoOptions(step_length_s=0.5), out,
                     track_vehicles=True) as sess:
        assert sess.is_open and sess.time_s == 0.0
        for k in range(1, 41):
            assert sess.step() == pytest.approx(0.5 * k)
        assert sess.time_s == pytest.approx(20.0) and sess.steps == 40
        states = sess.vehicle_states()
        assert len(states) == len(sess.conn.vehicle.getIDList()) > 10
        assert set(states.lane_index) <= {0, 1, 2, 3}
        assert (states.speed_mps > 0).all()
        assert sess.run_until(25.0) == pytest.approx(25.0)
    assert not sess.is_open
    sess.close()  # idempotent
    for name in ("fcd", "tripinfo", "collisions"):
        ET.parse(sess.outputs[name])  # complete XML after close
    assert sess.outputs["log"].is_file()
    assert sess.outputs["fcd"] == (out / OUTPUT_FILES["fcd"]).resolve()
    with pytest.raises(SumoStepError):
        sess.step()


@pytest.mark.sumo
def test_closed_on_exception_and_restartable(tmp_path, straight_net, routes):
    import libsumo

    with pytest.raises(ZeroDivisionError):
        with SumoSession(straight_net.path, [routes], [], SumoOptions(), tmp_path / "a") as sess:
            sess.step()
            1 / 0
    assert not libsumo.isLoaded()
    ET.parse(tmp_path / "a" / "tripinfo.xml")  # SUMO closed its outputs
    with SumoSession(straight_net.path, [routes], [], SumoOptions(), tmp_path / "b") as sess:
        with pytest.raises(SumoStartError, match="already running"):
            SumoSession(straight_net.path, [routes], [], SumoOptions(), tmp_path / "c").start()
        sess.step()


@pytest.mark.sumo
@pytest.mark.parametrize("backend", ["libsumo", "traci"])
def test_start_errors_are_one_line(tmp_path, straight_net, routes, backend):
    import libsumo

    def err(net, r=(), a=(), **o):
        with pytest.raises(SumoStartError) as info:
            with SumoSession(net, r, a, SumoOptions(**o), tmp_path / "out", backend=backend):
                pass
        msg = str(info.value)
        assert "\n" not in msg and msg.startswith("SUMO failed to start: "), msg
        return msg

    assert "net file" in err(tmp_path / "missing.net.xml") and "does not exist" in err(
        tmp_path / "missing.net.xml")
    assert "route file" in err(straight_net.path, [tmp_path / "missing.rou.xml"])
    # a value SUMO itself refuses (the policy does not read numbers)
    assert "'abc' is not a valid integer" in err(straight_net.path,
                                                 extra_args=("--max-num-vehicles", "abc"))
    bad_add = tmp_path / "bad.add.xml"
    bad_add.write_text('<additional><inductionLoop id="d" lane="nolane_0" pos="1" '
                       'period="60" file="x.xml"/></additional>')
    assert "nolane_0" in err(straight_net.path, [routes], [bad_add])
    bad_net = tmp_path / "bad.net.xml"
    bad_net.write_text("<net><edge id='a'>")  # truncated XML
    msg = err(bad_net)
    assert len(msg) > len("SUMO failed to start: ") + 5
    assert not libsumo.isLoaded()
    # and a good start still works afterwards
    with SumoSession(straight_net.path, [routes], [], SumoOptions(), tmp_path / "ok",
                     backend=backend) as sess:
        sess.step()


@pytest.mark.sumo
def test_runs_without_sumo_home(tmp_path, straight_net, routes):
    """The installed product needs no SUMO_HOME: a fresh interpreter without it runs."""
    env = {k: v for k, v in os.environ.items() if k != "SUMO_HOME"}
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    code = (
        "import os, sys\n"
        "from sumo_formation.sumo.session import SumoSession\n"
        "from sumo_formation.sumo.settings import SumoOptions\n"
        "assert 'SUMO_HOME' not in os.environ\n"
        f"with SumoSession({str(straight_net.path)!r}, [{str(routes)!r}], [], SumoOptions(), "
        f"{str(tmp_path / 'out')!r}) as s:\n"
        "    [s.step() for _ in range(10)]\n"
        "    print(os.environ['SUMO_HOME'])\n")
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert Path(proc.stdout.strip().splitlines()[-1]) == sumo_home()
    assert "SUMO_HOME" not in (tmp_path / "out" / "sumo.log").read_text()
