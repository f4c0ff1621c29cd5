"""A minimal parameter server: PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET.

A handful of real parameter names per flavour so ground stations finish their parameter download
and find the values they look for.  Values are stored in the flavour's own units (ArduPilot
Copter's ``WPNAV_RADIUS`` is centimetres, for instance); :meth:`ParamStore.acceptance_radius_m`
and friends convert to SI for the autopilot.

Encoding: ArduPilot sends integer parameters C-cast to float (``MAV_PROTOCOL_CAPABILITY_PARAM_
ENCODE_C_CAST``); PX4 packs the integer's bytes into the float field (``..._BYTEWISE``).  Both
are advertised in AUTOPILOT_VERSION so clients decode correctly.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mav

REAL32 = mav.MAV_PARAM_TYPE_REAL32
INT32 = mav.MAV_PARAM_TYPE_INT32


@dataclass
class Param:
    name: str
    value: float
    ptype: int


def _table(autopilot: str, vehicle: str, sysid: int, cruise_m_s: float) -> list[Param]:
    if autopilot == "px4":
        rows = [
            ("MAV_SYS_ID", sysid, INT32), ("NAV_ACC_RAD", 10.0 if vehicle == "plane" else 2.0,
                                           REAL32),
            ("NAV_LOITER_RAD", 80.0 if vehicle == "plane" else 2.0, REAL32),
            ("RTL_RETURN_ALT", 60.0, REAL32), ("MIS_TAKEOFF_ALT", 20.0, REAL32),
            ("GF_ACTION", 1, INT32), ("COM_OF_LOSS_T", 0.5, REAL32), ("COM_OBL_RC_ACT", 5, INT32),
            ("MIS_DIST_1WP", 900.0, REAL32), ("MIS_TKO_LAND_REQ", 0, INT32),
            ("NAV_DLL_ACT", 0, INT32), ("COM_DL_LOSS_T", 10.0, REAL32),
        ]
        if vehicle == "plane":
            rows.append(("FW_AIRSPD_TRIM", cruise_m_s, REAL32))
        else:
            rows.append(("MPC_XY_CRUISE", cruise_m_s, REAL32))
        return [Param(n, float(v), t) for n, v, t in rows]
    if vehicle == "plane":
        rows = [("SYSID_THISMAV", sysid, INT32), ("WP_RADIUS", 10, INT32),
                ("WP_LOITER_RAD", 60, INT32), ("AIRSPEED_CRUISE", cruise_m_s, REAL32),
                ("RTL_ALTITUDE", 60.0, REAL32), ("TKOFF_ALT", 20.0, REAL32),
                ("FS_GCS_ENABL", 0, INT32), ("FS_LONG_ACTN", 0, INT32),
                ("FS_LONG_TIMEOUT", 5.0, REAL32)]
    else:
        rows = [("SYSID_THISMAV", sysid, INT32), ("WPNAV_RADIUS", 200.0, REAL32),
                ("WPNAV_SPEED", cruise_m_s * 100.0, REAL32), ("RTL_ALT", 6000.0, REAL32),
                ("GUID_TIMEOUT", 3.0, REAL32), ("AUTO_OPTIONS", 0, INT32),
                ("FS_GCS_ENABLE", 0, INT32), ("FS_GCS_TIMEOUT", 5.0, REAL32)]
    rows += [("FENCE_ENABLE", 1, INT32), ("FENCE_ACTION", 0, INT32)]
    return [Param(n, float(v), t) for n, v, t in rows]


class ParamStore:
    """Parameters of one vehicle, in a fixed order (PARAM_VALUE.param_index)."""

    def __init__(self, autopilot: str, vehicle: str, sysid: int, cruise_m_s: float) -> None:
        self.autopilot = autopilot
        self.vehicle = vehicle
        self._params = _table(autopilot, vehicle, sysid, cruise_m_s)
        self._index = {p.name: i for i, p in enumerate(self._params)}

    def __len__(self) -> int:
        return len(self._params)

    def get(self, name: str) -> float:
        return self._params[self._index[name]].value

    def has(self, name: str) -> bool:
        return name in self._index

    def set(self, name: str, value: float) -> Param | None:
        """Set a parameter (rounded for integer types); None if it does not exist."""
        i = self._index.get(name)
        if i is None:
            return None
        p = self._params[i]
        p.value = float(round(value)) if p.ptype == INT32 else float(value)
        return p

    def by_index(self, index: int) -> Param | None:
        return self._params[index] if 0 <= index < len(self._params) else None

    def index_of(self, name: str) -> int:
        return self._index.get(name, -1)

    def all(self) -> list[Param]:
        return list(self._params)

    # --- wire encoding ---------------------------------------------------------------------
    def encode_value(self, p: Param) -> float:
        if p.ptype == INT32 and self.autopilot == "px4":
            return struct.unpack("<f", struct.pack("<i", int(p.value)))[0]
        return p.value

    def decode_value(self, name: str, wire_value: float, wire_type: int) -> float:
        i = self._index.get(name)
        ptype = self._params[i].ptype if i is not None else wire_type
        if ptype == INT32 and self.autopilot == "px4":
            return float(struct.unpack("<i", struct.pack("<f", wire_value))[0])
        return wire_value

    # --- SI views used by the autopilot ---------------------------------------------------
    def acceptance_radius_m(self) -> float:
        if self.autopilot == "px4":
            return self.get("NAV_ACC_RAD")
        if self.vehicle == "plane":
            return self.get("WP_RADIUS")
        return self.get("WPNAV_RADIUS") / 100.0

    def cruise_m_s(self) -> float:
        if self.autopilot == "px4":
            return self.get("FW_AIRSPD_TRIM" if self.vehicle == "plane" else "MPC_XY_CRUISE")
        if self.vehicle == "plane":
            return self.get("AIRSPEED_CRUISE")
        return self.get("WPNAV_SPEED") / 100.0

    def set_cruise_m_s(self, speed_m_s: float) -> None:
        if self.autopilot == "px4":
            self.set("FW_AIRSPD_TRIM" if self.vehicle == "plane" else "MPC_XY_CRUISE", speed_m_s)
        elif self.vehicle == "plane":
            self.set("AIRSPEED_CRUISE", speed_m_s)
        else:
            self.set("WPNAV_SPEED", speed_m_s * 100.0)

    def loiter_radius_m(self) -> float:
        if self.autopilot == "px4":
            return self.get("NAV_LOITER_RAD")
        return self.get("WP_LOITER_RAD") if self.vehicle == "plane" else 2.0

    def rtl_alt_m(self) -> float:
        if self.autopilot == "px4":
            return self.get("RTL_RETURN_ALT")
        return self.get("RTL_ALTITUDE") if self.vehicle == "plane" else self.get("RTL_ALT") / 100

    def takeoff_alt_m(self) -> float:
        if self.autopilot == "px4":
            return self.get("MIS_TAKEOFF_ALT")
        return self.get("TKOFF_ALT") if self.vehicle == "plane" else 10.0

    def sysid(self) -> int:
        return int(self.get("MAV_SYS_ID" if self.autopilot == "px4" else "SYSID_THISMAV"))

    def value_message(self, p: Param):
        """PARAM_VALUE of ``p`` (its value encoded as the firmware sends it)."""
        return mav.MAVLink_param_value_message(p.name.encode(), self.encode_value(p), p.ptype,
                                               len(self), self.index_of(p.name))

    def set_fence_action(self, action: str) -> None:
        """The fence breach action ("report" | "hold" | "rtl" | "land") as the firmware's
        parameter: PX4 GF_ACTION, ArduPilot FENCE_ACTION."""
        if self.autopilot == "px4":
            self.set("GF_ACTION", {"report": 1, "hold": 2, "rtl": 3, "land": 5}[action])
        else:
            self.set("FENCE_ACTION", {"report": 0, "rtl": 1, "land": 2, "hold": 5}[action])

    def fence_action(self) -> str:
        """The fence breach action the parameters select (see :meth:`set_fence_action`)."""
        if self.autopilot == "px4":
            return {2: "hold", 3: "rtl", 4: "land", 5: "land"}.get(
                int(self.get("GF_ACTION")), "report")
        return {1: "rtl", 2: "land", 3: "rtl", 4: "hold", 5: "hold"}.get(
            int(self.get("FENCE_ACTION")), "report")

    def gcs_failsafe(self) -> tuple[str | None, float]:
        """The ground-station-loss failsafe: (action "hold" | "rtl" | "land", or None when off;
        timeout s).  ArduCopter FS_GCS_ENABLE / FS_GCS_TIMEOUT (1-3, 6 RTL; 4, 5 land; 7 brake),
        ArduPlane FS_GCS_ENABL / FS_LONG_ACTN (1 RTL; 0 continues AUTO) / FS_LONG_TIMEOUT,
        PX4 NAV_DLL_ACT (1 hold, 2 return, 3 land) / COM_DL_LOSS_T."""
        if self.autopilot == "px4":
            action = {1: "hold", 2: "rtl", 3: "land"}.get(int(self.get("NAV_DLL_ACT")))
            return action, self.get("COM_DL_LOSS_T")
        if self.vehicle == "plane":
            if int(self.get("FS_GCS_ENABL")) < 1:
                return None, 0.0
            return {1: "rtl", 2: "land"}.get(int(self.get("FS_LONG_ACTN"))), \
                self.get("FS_LONG_TIMEOUT")
        action = {1: "rtl", 2: "rtl", 3: "rtl", 6: "rtl", 4: "land", 5: "land",
                  7: "hold"}.get(int(self.get("FS_GCS_ENABLE")))
        return action, self.get("FS_GCS_TIMEOUT")

    def offboard_loss_timeout_s(self) -> float:
        return self.get("COM_OF_LOSS_T") if self.autopilot == "px4" else self.get("GUID_TIMEOUT") \
            if self.has("GUID_TIMEOUT") else 3.0
