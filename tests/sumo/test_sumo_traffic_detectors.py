"""Background demand files, detector files, output parsers, and a free-flow E1 check."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from sumo_formation.sumo import SumoError
from sumo_formation.sumo.detectors import (COLLISION_COLUMNS, E1_COLUMNS, EDGEDATA_COLUMNS,
                                           FCD_COLUMNS, SSM_COLUMNS, TRIPINFO_COLUMNS,
                                           read_collisions, read_e1, read_edgedata, read_fcd,
                                           read_route_lanes, read_ssm, read_tripinfo,
                                           write_detectors)
from sumo_formation.sumo.session import SumoSession
from sumo_formation.sumo.settings import SumoOptions
from sumo_formation.sumo.traffic import (FlowSpec, VehicleTypeSpec, default_background_vtypes,
                                         formation_vtype, per_lane_flows, split_total_flow,
                                         write_routes)
from sumo_testnet import straight_net  # noqa: F401  (pytest fixture)

DEMAND_VPH_PER_LANE = 600.0
WARMUP_S = 120.0
MEASURE_S = 600.0
E1_PERIOD_S = 30.0
STATIONS_M = (300.0, 1000.0, 1700.0)  # 1000 m is the e0/e1 boundary


def test_write_routes_xml(tmp_path):
    flows = (per_lane_flows([600, 500, 0, 400])
             + (FlowSpec(120, depart_lane="random", depart_speed=25.0, arrivals="poisson"),))
    types = default_background_vtypes(car_share=0.8, car_follow_model="IDM",
                                      lane_change_model="SL2015")
    p = write_routes(tmp_path / "r.rou.xml", ["e0", "e1"], flows, types, begin_s=5, end_s=65)
    root = ET.parse(p).getroot()
    vt = {e.get("id"): e for e in root.iter("vType")}
    assert set(vt) == {"formation", "bg_car", "bg_truck"}
    f = vt["formation"]
    assert (f.get("length"), f.get("width"), f.get("color")) == ("5", "1.8", "1,0,0")
    assert {q.get("key"): q.get("value") for q in f.iter("param")} == {
        "has.ssm.device": "true", "has.fcd.device": "true"}
    dist = root.find("vTypeDistribution")
    assert dist.get("id") == "background_mix"
    assert {e.get("id"): float(e.get("probability")) for e in dist} == pytest.approx(
        {"bg_car": 0.8, "bg_truck": 0.2})
    assert {e.get("carFollowModel") for e in dist} == {"IDM"}
    assert {e.get("laneChangeModel") for e in dist} == {"SL2015"}
    routes = {r.get("id"): r.get("edges") for r in root.iter("route")}
    assert routes == {"background": "e0 e1", "formation": "e0 e1"}
    fl = {e.get("id"): e.attrib for e in root.iter("flow")}
    assert set(fl) == {"bg_0", "bg_1", "bg_3", "bg_random_3"}
    assert fl["bg_0"]["vehsPerHour"] == "600" and fl["bg_0"]["departLane"] == "0"
    assert fl["bg_0"]["departSpeed"] == "desired" and fl["bg_0"]["type"] == "background_mix"
    assert (fl["bg_0"]["begin"], fl["bg_0"]["end"]) == ("5", "65")
    poisson = [a for a in fl.values() if "period" in a]
    assert len(poisson) == 1 and poisson[0]["period"] == f"exp({120 / 3600!r})"
    assert poisson[0]["departLane"] == "random" and poisson[0]["departSpeed"] == "25"
    split = split_total_flow(3000, 4, shares=[1, 1, 2, 0])
    assert [s.vehs_per_hour for s in split] == [750, 750, 1500]
    assert [s.depart_lane for s in split] == [0, 1, 2]
    for bad in (dict(vehs_per_hour=-1), dict(vehs_per_hour=1, depart_lane="left"),
                dict(vehs_per_hour=1, depart_speed="fast"), dict(vehs_per_hour=1, arrivals="x")):
        with pytest.raises(ValueError):
            FlowSpec(**bad)
    with pytest.raises(ValueError):
        VehicleTypeSpec(id="x", car_follow_model="Foo")
    assert formation_vtype(ssm=False, fcd=False).params == {}


@pytest.mark.sumo
def test_detector_layout(tmp_path, straight_net):
    lanes = read_route_lanes(straight_net.path, straight_net.route)
    assert list(lanes["lane_index"]) == [0, 1, 2, 3] * 2
    assert list(lanes["offset_m"]) == [0.0] * 4 + [1000.0] * 4
    layout = write_detectors(tmp_path / "d.add.xml", straight_net.path, straight_net.route,
                             [10.0, 1000.0, 1999.0], tmp_path / "out", period_s=60)
    assert len(layout) == 12
    assert list(layout["edge"]) == ["e0"] * 4 + ["e1"] * 8
    np.testing.assert_allclose(layout["pos_m"], [10.0] * 4 + [0.0] * 4 + [999.0] * 4)
    root = ET.parse(tmp_path / "d.add.xml").getroot()
    loops = root.findall("inductionLoop")
    assert [e.get("id") for e in loops] == list(layout["detector"])
    assert {e.get("period") for e in loops} == {"60"}
    assert {e.get("file") for e in loops} == {str((tmp_path / "out" / "e1.xml").resolve())}
    assert root.find("edgeData").get("file") == str((tmp_path / "out" / "edgedata.xml").resolve())
    with pytest.raises(ValueError, match="outside the route"):
        write_detectors(tmp_path / "x.add.xml", straight_net.path, straight_net.route, [2500.0],
                        tmp_path / "out")
    with pytest.raises(ValueError, match="not in the network"):
        read_route_lanes(straight_net.path, ["e0", "nope"])


@pytest.fixture(scope="module")
def free_flow_run(tmp_path_factory, straight_net):
    """Background only, 600 veh/h on each of 4 lanes, car/truck mix, 0.5 s steps."""
    d = tmp_path_factory.mktemp("free_flow")
    out = d / "out"
    end = WARMUP_S + MEASURE_S
    routes = write_routes(d / "bg.rou.xml", straight_net.route,
                          per_lane_flows(DEMAND_VPH_PER_LANE, straight_net.n_lanes), end_s=end)
    layout = write_detectors(d / "det.add.xml", straight_net.path, straight_net.route, STATIONS_M, out,
                             period_s=E1_PERIOD_S, edgedata_period_s=60.0)
    opts = SumoOptions(step_length_s=0.5, seed=1, end_s=end, fcd_period_s=10.0)
    with SumoSession(straight_net.path, [routes], [d / "det.add.xml"], opts, out) as sess:
        sess.run_until(end)
    return out, layout


@pytest.mark.sumo
def test_e1_flows_match_the_demand(free_flow_run):
    out, layout = free_flow_run
    e1 = read_e1(out / "e1.xml")
    assert tuple(e1.columns) == E1_COLUMNS
    assert set(e1["detector"]) == set(layout["detector"])
    assert e1["station"].dtype == "Int64" and set(e1["lane"]) == {0, 1, 2, 3}
    # no vehicle reached 1000 m in the first 30 s: SUMO's speed -1 is read as NaN
    first = e1[(e1["begin_s"] == 0.0) & (e1["station"] >= 1)]
    assert first["speed_mps"].isna().all() and (first["n_veh"] == 0).all()
    win = e1[(e1["begin_s"] >= WARMUP_S) & (e1["end_s"] <= WARMUP_S + MEASURE_S)]
    assert win.groupby("station")["begin_s"].nunique().eq(MEASURE_S / E1_PERIOD_S).all()
    # measured flow: vehicles counted over the window, per hour
    per_station = win.groupby("station")["n_veh"].sum() * 3600.0 / MEASURE_S
    demand = DEMAND_VPH_PER_LANE * 4
    rel = (per_station - demand).abs() / demand
    assert (rel < 0.10).all(), per_station.to_dict()
    # mean of the interval flows says the same
    mean_flow = win.groupby(["station", "begin_s"])["flow_vph"].sum().groupby("station").mean()
    np.testing.assert_allclose(mean_flow, per_station, rtol=1e-9)
    assert (win["speed_mps"].dropna().between(15.0, 40.0)).all()
    assert (win["occupancy_pct"] >= 0).all()


@pytest.mark.sumo
def test_parsers_on_free_flow_outputs(free_flow_run):
    out, _ = free_flow_run
    trips = read_tripinfo(out / "tripinfo.xml")
    assert tuple(trips.columns) == TRIPINFO_COLUMNS
    done = trips[trips["finished"]]
    assert len(done) > 400  # of 2400 veh/h x 720 s = 480 departures
    np.testing.assert_allclose(done["duration_s"], done["arrival_s"] - done["depart_s"], atol=1e-6)
    assert set(trips["vtype"]) == {"bg_car", "bg_truck"}
    share = (trips["vtype"] == "bg_truck").mean()
    assert 0.05 < share < 0.15  # 10 % trucks drawn from the vTypeDistribution
    assert done["route_length_m"].between(1980.0, 2000.0).all()
    assert (done["time_loss_s"] >= 0).all()

    fcd = read_fcd(out / "fcd.xml")
    assert tuple(fcd.columns) == FCD_COLUMNS
    assert set(np.round(fcd["time_s"] % 10.0, 6)) <= {0.0}  # --device.fcd.period 10
    assert fcd["lane"].str.match(r"^e[01]_[0-3]$").all()
    one = read_fcd(out / "fcd.xml", ids=[fcd["id"].iloc[0]])
    assert set(one["id"]) == {fcd["id"].iloc[0]}

    ed = read_edgedata(out / "edgedata.xml")
    assert tuple(ed.columns) == EDGEDATA_COLUMNS
    assert set(ed["edge"]) == {"e0", "e1"}
    assert (ed.groupby("begin_s").size() == 2).all()
    busy = ed[ed["begin_s"] >= WARMUP_S]
    assert busy["speed_mps"].between(15.0, 40.0).all()
    assert (busy["density_vpkm"] > 0).all()

    col = read_collisions(out / "collisions.xml")
    assert tuple(col.columns) == COLLISION_COLUMNS and col.empty


def test_ssm_and_collision_parsers_on_samples(tmp_path):
    (tmp_path / "ssm.xml").write_text(
        '<?xml version="1.0"?>\n<!-- config -->\n<SSMLog>\n'
        '  <conflict begin="1.00" end="6.00" ego="f1" foe="bg">\n'
        '    <minTTC time="2.0" position="56.0,-7.5" type="3" value="2.07" speed="10"/>\n'
        '    <maxDRAC time="2.5" position="57.0,-7.5" type="3" value="4.69" speed="10"/>\n'
        '    <PET time="NA" position="NA" type="NA" value="NA" speed="NA"/>\n'
        '  </conflict>\n'
        '  <globalMeasures ego="f1"><timeSpan values="0 1"/></globalMeasures>\n</SSMLog>\n')
    ssm = read_ssm(tmp_path / "ssm.xml")
    assert tuple(ssm.columns) == SSM_COLUMNS and len(ssm) == 1
    r = ssm.iloc[0]
    assert (r["ego"], r["foe"], r["begin_s"], r["end_s"]) == ("f1", "bg", 1.0, 6.0)
    assert (r["min_ttc_s"], r["min_ttc_time_s"], r["min_ttc_x_m"], r["min_ttc_y_m"],
            r["min_ttc_type"]) == (2.07, 2.0, 56.0, -7.5, 3.0)
    assert r["max_drac_mps2"] == 4.69 and np.isnan(r["pet_s"]) and np.isnan(r["max_mdrac_mps2"])
    (tmp_path / "col.xml").write_text(
        '<collisions>\n  <collision time="0.10" type="collision" lane="e0_1" pos="100.0" '
        'collider="a" victim="b" colliderType="car" victimType="formation" '
        'colliderSpeed="3.0" victimSpeed="20.0"/>\n</collisions>\n')
    col = read_collisions(tmp_path / "col.xml")
    assert col.iloc[0].to_dict() == {
        "time_s": 0.1, "type": "collision", "lane": "e0_1", "pos_m": 100.0, "collider": "a",
        "victim": "b", "collider_type": "car", "victim_type": "formation",
        "collider_speed_mps": 3.0, "victim_speed_mps": 20.0}
    (tmp_path / "trunc.xml").write_text("<collisions><collision time='1'")
    with pytest.raises(SumoError, match="not a complete SUMO output"):
        read_collisions(tmp_path / "trunc.xml")
    with pytest.raises(FileNotFoundError):
        read_ssm(tmp_path / "missing.xml")
    assert tuple(read_ssm(tmp_path / "missing.xml", missing_ok=True).columns) == SSM_COLUMNS


def test_flows_are_written_in_departure_order_so_sumo_runs_them_all(tmp_path, straight_net):
    """SUMO reads a route file in departure order (--route-steps ahead of its clock): a
    flow written after one that begins later was read after its own begin and dropped.
    The penetration scenario's warm-up flows of the on-ramp (begin 0) came after the main
    flows of the formations' share (begin = the warm-up's end): no ramp traffic in the
    warm-up. The flows now go out sorted by begin."""
    import subprocess

    from sumo_formation.sumo.detectors import read_tripinfo
    from sumo_formation.sumo.session import sumo_binary

    main = (FlowSpec(1800, depart_lane=0, id="main_w", end_s=300.0),
            FlowSpec(1800, depart_lane=0, id="main", begin_s=300.0))
    other = (("other", ["e0", "e1"], (FlowSpec(600, depart_lane=1, id="early", end_s=300.0),
                                      FlowSpec(600, depart_lane=1, id="late", begin_s=300.0))),)
    p = write_routes(tmp_path / "r.rou.xml", ["e0", "e1"], main,
                     default_background_vtypes(), begin_s=0.0, end_s=600.0, more_routes=other)
    order = [e.get("id") for e in ET.parse(p).getroot().iter("flow")]
    assert order == ["main_w", "early", "main", "late"]
    subprocess.run([str(sumo_binary("sumo")), "-n", str(straight_net.path), "-r", str(p),
                    "--end", "400", "--no-step-log", "true", "--tripinfo-output",
                    str(tmp_path / "trips.xml"), "--tripinfo-output.write-unfinished", "true"],
                   check=True, capture_output=True)
    ids = read_tripinfo(tmp_path / "trips.xml").id
    assert ids.str.startswith("early.").sum() >= 45  # 600 veh/h for 300 s: 50
    assert ids.str.startswith("main_w.").sum() >= 145
