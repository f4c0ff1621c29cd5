"""In-process tests of the sim's parts: modes, params, link faults, mission server, fence,
dynamics limits, and the import boundary.  No sockets, no subprocesses."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs_planner.frames import LocalFrame
from sim.dynamics import Command, VehicleProfile, VehicleState, step
from sim.fence import FenceGeometry, point_in_polygon
from sim.guidance import Leg, LegFollower, fillet
from sim.link import Endpoint, LinkFaults, _Direction
from sim.mission_server import FENCE, MISSION, MissionServer, StoredItem
from sim.modes import Mode, ModeCodec
from sim.params import ParamStore

SIM_DIR = Path(__file__).resolve().parents[1] / "sim"


# --- import boundary -------------------------------------------------------------------------
def test_sim_imports_only_units_frames_pymavlink_numpy_stdlib():
    allowed_pkg = {"gcs_planner.units", "gcs_planner.frames"}
    import sys
    stdlib = set(sys.stdlib_module_names)
    for path in SIM_DIR.glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module or ""]
            for name in names:
                top = name.split(".")[0]
                ok = (top in stdlib or top in ("sim", "pymavlink", "numpy")
                      or name in allowed_pkg)
                assert ok, f"{path.name} imports {name}"


def test_package_never_imports_sim():
    pkg = SIM_DIR.parent / "gcs_planner"
    for path in pkg.rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                assert all(a.name.split(".")[0] != "sim" for a in node.names), path
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                assert (node.module or "").split(".")[0] != "sim", path


def test_modules_stay_small():
    for path in SIM_DIR.glob("*.py"):
        assert len(path.read_text().splitlines()) <= 500, path.name


# --- modes -------------------------------------------------------------------------------------
def test_px4_custom_mode_packing():
    c = ModeCodec("px4", "plane")
    assert c.custom_mode(Mode.MISSION) == (4 << 16) | (4 << 24)
    assert c.custom_mode(Mode.OFFBOARD) == 6 << 16
    assert c.custom_mode(Mode.HOLD) == (4 << 16) | (3 << 24)
    assert c.custom_mode(Mode.RTL) == (4 << 16) | (5 << 24)
    assert c.mav_autopilot == mav.MAV_AUTOPILOT_PX4 and c.mav_type == mav.MAV_TYPE_FIXED_WING
    assert c.decode(1, 4, 4) == Mode.MISSION and c.decode(1, 6, 0) == Mode.OFFBOARD
    assert c.decode(1, 4, 3) == Mode.HOLD and c.decode(1, 99, 0) is None


@pytest.mark.parametrize("vehicle, expected", [
    ("plane", {Mode.MISSION: 10, Mode.RTL: 11, Mode.HOLD: 12, Mode.OFFBOARD: 15, Mode.MANUAL: 0}),
    ("copter", {Mode.MISSION: 3, Mode.OFFBOARD: 4, Mode.HOLD: 5, Mode.RTL: 6, Mode.LAND: 9}),
])
def test_ardupilot_mode_numbers(vehicle, expected):
    c = ModeCodec("ardupilot", vehicle)
    assert c.mav_autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA
    for mode, number in expected.items():
        assert c.custom_mode(mode) == number
        assert c.decode(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number, 0) == mode
    base = c.base_mode(Mode.MISSION, armed=True)
    assert base & mav.MAV_MODE_FLAG_SAFETY_ARMED and base & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not c.base_mode(Mode.MISSION, armed=False) & mav.MAV_MODE_FLAG_SAFETY_ARMED


# --- params ------------------------------------------------------------------------------------
def test_params_units_and_encoding():
    ap = ParamStore("ardupilot", "copter", 7, 5.0)
    assert ap.acceptance_radius_m() == pytest.approx(2.0)        # WPNAV_RADIUS is cm
    assert ap.sysid() == 7
    p = ap.by_index(ap.index_of("SYSID_THISMAV"))
    assert ap.encode_value(p) == 7.0                              # C-cast
    px4 = ParamStore("px4", "plane", 3, 9.0)
    p = px4.by_index(px4.index_of("MAV_SYS_ID"))
    wire = px4.encode_value(p)
    assert wire != 3.0 and px4.decode_value("MAV_SYS_ID", wire, p.ptype) == 3.0  # bytewise
    px4.set("NAV_ACC_RAD", 15.0)
    assert px4.acceptance_radius_m() == 15.0 and px4.cruise_m_s() == 9.0


# --- link faults ---------------------------------------------------------------------------------
def _run_direction(faults, seed, n=2000):
    d = _Direction(faults, seed)
    out = []
    for i in range(n):
        d.push(i * 1e-3, i)
        out += d.due(i * 1e-3)
    out += d.due(10.0)
    return out, d


def test_link_faults_are_seeded_and_close_to_their_rates():
    f = LinkFaults(loss=0.2, dup=0.1, reorder=0.1)
    a, da = _run_direction(f, 42)
    b, _ = _run_direction(f, 42)
    c, _ = _run_direction(f, 43)
    assert a == b and a != c
    assert 0.15 < da.dropped / 2000 < 0.25
    assert da.duplicated > 50 and da.reordered > 50
    assert any(x > y for x, y in zip(a, a[1:], strict=False))  # something arrived out of order


def test_link_latency_holds_packets():
    d = _Direction(LinkFaults(latency_ms=200), 1)
    d.push(0.0, "p")
    assert d.due(0.1) == [] and d.due(0.25) == ["p"]


def test_endpoint_parse():
    assert Endpoint.parse("udpin:127.0.0.1:0") == Endpoint("udpin", "127.0.0.1", 0)
    assert Endpoint.parse("udpout:127.0.0.1:14550").mode == "udpout"
    with pytest.raises(ValueError, match="udpin"):
        Endpoint.parse("tcp:1.2.3.4:5")


# --- mission server ----------------------------------------------------------------------------
class _Clock:
    t = 0.0

    def __call__(self):
        return self.t


def _server(autopilot="px4", **kw):
    sent = []
    stored = []
    clock = _Clock()
    home = StoredItem(0, 0, 16, 0, 1, 0, 0, 0, 0, 418781000, -876298000, 180.0, 0)
    srv = MissionServer(autopilot, sent.append, lambda: home, stored.append, clock=clock, **kw)
    return srv, sent, stored, clock


def _item_msg(seq, cmd=16, frame=3, mission_type=0, x=418781000, y=-876298000, p1=0.0):
    return mav.MAVLink_mission_item_int_message(1, 1, seq, frame, cmd, 0, 1, p1, 0, 0, 0, x, y,
                                                30.0, mission_type)


PEER = (255, 190)


def _upload(srv, sent, msgs, mission_type=0):
    srv.handle(mav.MAVLink_mission_count_message(1, 1, len(msgs), mission_type), PEER)
    for m in msgs:
        srv.handle(m, PEER)
    return sent[-1]


def test_upload_happy_path_and_download():
    srv, sent, stored, _ = _server()
    ack = _upload(srv, sent, [_item_msg(i) for i in range(3)])
    assert ack.get_type() == "MISSION_ACK" and ack.type == mav.MAV_MISSION_ACCEPTED
    assert [m.seq for m in sent if m.get_type() == "MISSION_REQUEST_INT"] == [0, 1, 2]
    assert stored == [MISSION] and len(srv.items()) == 3
    srv.handle(mav.MAVLink_mission_request_list_message(1, 1, 0), PEER)
    assert sent[-1].get_type() == "MISSION_COUNT" and sent[-1].count == 3
    srv.handle(mav.MAVLink_mission_request_int_message(1, 1, 2, 0), PEER)
    assert sent[-1].get_type() == "MISSION_ITEM_INT" and sent[-1].x == 418781000


@pytest.mark.parametrize("bad, result", [
    (_item_msg(1, cmd=31337), mav.MAV_MISSION_UNSUPPORTED),
    (_item_msg(1, frame=mav.MAV_FRAME_LOCAL_NED), mav.MAV_MISSION_UNSUPPORTED_FRAME),
    (_item_msg(2), mav.MAV_MISSION_INVALID_SEQUENCE),
    (_item_msg(1, x=950_000_000), mav.MAV_MISSION_INVALID_PARAM5_X),
    (_item_msg(1, cmd=5001), mav.MAV_MISSION_UNSUPPORTED),   # a fence vertex in a mission
])
def test_upload_nacks(bad, result):
    srv, sent, stored, _ = _server()
    srv.handle(mav.MAVLink_mission_count_message(1, 1, 3, 0), PEER)
    srv.handle(_item_msg(0), PEER)
    srv.handle(bad, PEER)
    assert sent[-1].get_type() == "MISSION_ACK" and sent[-1].type == result
    assert stored == [] and srv.items() == []          # nothing replaced


def test_too_many_items_and_fence_vertex_count():
    srv, sent, _, _ = _server(max_items={0: 5, 1: 10, 2: 2})
    srv.handle(mav.MAVLink_mission_count_message(1, 1, 6, 0), PEER)
    assert sent[-1].type == mav.MAV_MISSION_NO_SPACE
    # a 4-vertex exclusion polygon sent with only 3 vertices
    verts = [_item_msg(i, cmd=5002, mission_type=FENCE, p1=4.0) for i in range(3)]
    ack = _upload(srv, sent, verts, FENCE)
    assert ack.type == mav.MAV_MISSION_INVALID_PARAM1


def test_duplicates_timeouts_and_reack():
    srv, sent, _, clock = _server()
    srv.handle(mav.MAVLink_mission_count_message(1, 1, 2, 0), PEER)
    srv.handle(_item_msg(0), PEER)
    srv.handle(_item_msg(0), PEER)                       # duplicate: re-request seq 1
    assert [m.seq for m in sent if m.get_type() == "MISSION_REQUEST_INT"] == [0, 1, 1]
    clock.t = 1.6
    srv.tick()                                           # timeout: re-request again
    assert sent[-1].get_type() == "MISSION_REQUEST_INT" and sent[-1].seq == 1
    srv.handle(_item_msg(1), PEER)
    assert sent[-1].type == mav.MAV_MISSION_ACCEPTED
    srv.handle(_item_msg(1), PEER)                       # our ACK was lost: same ACK again
    assert sent[-1].get_type() == "MISSION_ACK" and sent[-1].type == mav.MAV_MISSION_ACCEPTED
    srv.handle(mav.MAVLink_mission_count_message(1, 1, 2, 0), PEER)
    for k in range(6):
        clock.t = 10.0 + 1.6 * (k + 1)
        srv.tick()
    assert sent[-1].get_type() == "MISSION_ACK"
    assert sent[-1].type == mav.MAV_MISSION_OPERATION_CANCELLED


def test_ardupilot_home_at_seq0_and_legacy_peer():
    srv, sent, _, _ = _server("ardupilot")
    assert len(srv.items()) == 1                         # home only
    legacy = [mav.MAVLink_mission_item_message(1, 1, i, 3, 16, 0, 1, 0, 0, 0, 0, 41.88, -87.63,
                                               30.0, 0) for i in range(3)]
    srv.handle(mav.MAVLink_mission_count_message(1, 1, 3, 0), PEER)
    srv.handle(legacy[0], PEER)
    assert sent[-1].get_type() == "MISSION_REQUEST"      # switched to legacy requests
    srv.handle(legacy[1], PEER)
    srv.handle(legacy[2], PEER)
    assert sent[-1].type == mav.MAV_MISSION_ACCEPTED
    items = srv.items()
    assert items[0].frame == mav.MAV_FRAME_GLOBAL and items[0].z == 180.0   # home, AMSL
    assert items[1].x == 418800000
    srv.handle(mav.MAVLink_mission_request_message(1, 1, 1, 0), PEER)
    assert sent[-1].get_type() == "MISSION_ITEM" and sent[-1].x == pytest.approx(41.88)
    srv.handle(mav.MAVLink_mission_clear_all_message(1, 1, 0), PEER)
    assert len(srv.items()) == 1


# --- fence and geometry ------------------------------------------------------------------------
def test_fence_breach_rules():
    frame = LocalFrame(41.0, -87.0)
    sq = [(0, 0), (100, 0), (100, 100), (0, 100)]
    hole = [(40, 40), (60, 40), (60, 60), (40, 60)]
    items = []
    for cmd, ring in ((5001, sq), (5002, hole)):
        for x, y in ring:
            lat, lon, _ = frame.enu_to_geodetic(x, y, 0.0)
            items.append(StoredItem(len(items), 0, cmd, 0, 1, 4.0, 0, 0, 0,
                                    int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)),
                                    0.0, 1))
    fence = FenceGeometry.from_items(items, frame)
    assert fence.breaches(10, 10) == []
    assert [z.inclusion for z in fence.breaches(50, 50)] == [False]
    assert [z.inclusion for z in fence.breaches(150, 50)] == [True]
    assert point_in_polygon(0.5, 0.5, [(0, 0), (1, 0), (1, 1), (0, 1)])


def test_dynamics_respects_limits():
    prof = VehicleProfile.plane()
    st = VehicleState(alt_rel_m=50, speed_m_s=9.0, on_ground=False)
    rates, speeds = [], []
    for _ in range(1000):
        step(st, Command(10.0, 1.0, 50.0), prof, 0.02, airborne_allowed=True)
        rates.append(st.heading_rate_rad_s)
        speeds.append(st.speed_m_s)
    assert max(abs(r) for r in rates) <= prof.turn_rate_max_rad_s + 1e-12
    assert max(abs(b - a) for a, b in zip(rates, rates[1:], strict=False)) <= \
        prof.heading_accel_max_rad_s2 * 0.02 + 1e-12
    assert min(speeds) >= prof.speed_min_m_s - 1e-12


def test_fillet_is_tangent_to_both_legs():
    d, arc, delta = fillet((0, 0), (100, 0), (100, 100), 20.0)
    assert delta == pytest.approx(math.pi / 2) and d == pytest.approx(20.0)
    assert (arc.cx_m, arc.cy_m, arc.direction) == (pytest.approx(80.0), pytest.approx(20.0), 1)


def test_copter_slows_for_a_sharp_corner():
    prof = VehicleProfile.copter()
    f = LegFollower(Leg(0, 0, 100, 0, next_xy=(0, 5)), prof, 5.0, 2.0)
    assert f.v_corner < 1.0


def test_second_gcs_is_denied_during_an_upload():
    srv, sent, _, _ = _server()
    srv.handle(mav.MAVLink_mission_count_message(1, 1, 2, 0), PEER)
    srv.handle(mav.MAVLink_mission_count_message(1, 1, 2, 0), (254, 1))
    assert sent[-1].get_type() == "MISSION_ACK" and sent[-1].type == mav.MAV_MISSION_DENIED
    assert sent[-1].target_system == 254
    srv.handle(_item_msg(0), PEER)                       # the first upload carries on
    srv.handle(_item_msg(1), PEER)
    assert sent[-1].type == mav.MAV_MISSION_ACCEPTED and sent[-1].target_system == 255
