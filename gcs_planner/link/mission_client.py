"""MAVLink mission protocol client (mavlink.io "Mission Protocol"): upload, download, clear, set
current, for the mission, fence and rally types, with the spec's timeouts and retries.

Upload::

    GCS  MISSION_COUNT(n)                 ->  vehicle
         <- MISSION_REQUEST_INT(seq)  (or legacy MISSION_REQUEST)
    GCS  MISSION_ITEM_INT(seq)            ->      ... once per request received
         <- MISSION_ACK(MAV_MISSION_ACCEPTED | error)

Download::

    GCS  MISSION_REQUEST_LIST             ->
         <- MISSION_COUNT(n)
    GCS  MISSION_REQUEST_INT(seq)         ->      seq = 0 .. n-1
         <- MISSION_ITEM_INT(seq)  (legacy MISSION_ITEM accepted)
    GCS  MISSION_ACK(ACCEPTED)            ->

Timeouts: every wait is ``timeout_s`` (default 1.5 s); after a timeout the last message is re-sent,
at most ``retries`` times in a row (default 5) without progress, then :class:`LinkError`.  Each
request the vehicle sends is answered once.  During an upload the vehicle drives the transfer: its
re-request of an item already sent is answered and shows the link is alive, so it restarts the
``retries`` count (at most :data:`MAX_REREQUESTS_PER_ITEM` times per item); the vehicle's own
timers end a transfer it gives up on (MAV_MISSION_OPERATION_CANCELLED, then a restart).  Silence is
measured in seconds, not in our timeouts: only :attr:`MissionClient.silence_s` without any
transfer message (longer than ArduPilot's 1 s and PX4's 0.25 s re-request intervals) counts as a
vehicle gone quiet.  Replies are taken only from the target system/component and addressed to us.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from gcs_planner.errors import ConfigError, LinkError, UploadRejected
from gcs_planner.link.dialect import mavlink, mission_result_name, mission_result_text
from gcs_planner.link.readback import (  # noqa: F401  (re-exported: part of this API)
    ItemMismatch,
    ReadbackMismatch,
    Tolerances,
    compare_items,
    storage_notes,
)
from gcs_planner.link.receive import TargetReceiver
from gcs_planner.link.transport import Transport
from gcs_planner.mission.items import GLOBAL_FRAMES, Firmware, MissionItem, MissionType, VehicleKind

log = logging.getLogger(__name__)

ProgressCallback = Callable[[int, int], None]
DEFAULT_TOLERANCES = Tolerances()
#: Download re-request pace (s): MAVSDK's mission servers give up after 5 x 0.5 s without a
#: new request and count each re-request against those 5, so a re-request every 0.4 s gets
#: four chances where the spec's 1.5 s gets one; ArduPilot and PX4 answer every request.
RE_REQUEST_S = 0.4

#: Silence (s) after which a vehicle mid-upload is taken to have forgotten the transfer (or the
#: final ACK to be lost): at least this, or two timeouts.  The vehicle re-requests the item it
#: waits for every 1 s (ArduPilot ``MissionItemProtocol::update``, plus stream slowdown) or 0.25 s
#: (PX4 ``MavlinkMissionManager``, ``_retry_timeout``); our simulator every 1.5 s.  A shorter wait
#: restarts transfers that were merely waiting for a re-request.
SILENCE_S = 3.0

#: A vehicle's re-requests of one item restart the retry count at most this many times.
MAX_REREQUESTS_PER_ITEM = 20

#: A download whose vehicle stops answering inside the transfer (an item re-requested for the
#: whole retry budget) is restarted with a new MISSION_REQUEST_LIST at most this many times.
DOWNLOAD_RESTARTS = 2

#: Whole uploads tried when the read-back shows an upload did not take effect.
UPLOAD_ATTEMPTS = 2


class _ItemSilence(Exception):
    """No answer to an item's requests within the retry budget (inside :meth:`download`)."""


class UploadUncertain(LinkError):
    """An upload whose end was not acknowledged and whose read-back did not show it.

    ``readback`` is what the vehicle holds (``None`` when the read-back failed too).
    """

    def __init__(self, message: str, *, endpoint: str | None = None,
                 readback: tuple[MissionItem, ...] | None = None) -> None:
        self.readback = readback
        super().__init__(message, endpoint=endpoint)

#: MISSION_ACK results that can be leftovers of an earlier transfer (duplicated or late).
_STALE_ACKS = frozenset({0, 13})  # ACCEPTED, INVALID_SEQUENCE


@dataclass(frozen=True)
class UploadResult:
    """What an upload achieved.

    ``verified`` is true only when the mission was downloaded again and matched item by item
    (:meth:`MissionClient.upload_verified`); a plain :meth:`MissionClient.upload` returns
    ``verified=False``.  An upload that failed raises instead of returning.
    """

    mission_type: MissionType
    count: int
    verified: bool
    items: tuple[MissionItem, ...]
    readback: tuple[MissionItem, ...] | None = None
    retries: int = 0
    duplicate_requests: int = 0
    legacy_requests: bool = False
    duration_s: float = 0.0
    endpoint: str = ""
    notes: tuple[str, ...] = field(default=())


def _item_to_msg(mav, item: MissionItem, target_system: int, target_component: int):
    return mav.mission_item_int_encode(
        target_system, target_component, item.seq, item.frame, item.command, item.current,
        item.autocontinue, item.param1, item.param2, item.param3, item.param4,
        item.x, item.y, item.z, int(item.mission_type),
    )


def item_from_msg(msg, mission_type: MissionType) -> MissionItem:
    """A :class:`MissionItem` from a MISSION_ITEM_INT or legacy MISSION_ITEM message."""
    x, y = msg.x, msg.y
    if msg.get_type() == "MISSION_ITEM":
        if msg.frame in GLOBAL_FRAMES:
            x, y = int(round(float(x) * 1e7)), int(round(float(y) * 1e7))
        else:
            x, y = int(round(float(x))), int(round(float(y)))
    return MissionItem(
        seq=int(msg.seq), frame=int(msg.frame), command=int(msg.command),
        current=1 if msg.current else 0, autocontinue=1 if msg.autocontinue else 0,
        param1=float(msg.param1), param2=float(msg.param2), param3=float(msg.param3),
        param4=float(msg.param4), x=int(x), y=int(y), z=float(msg.z),
        mission_type=MissionType(int(getattr(msg, "mission_type", mission_type))),
    )


def _same_type(msg, mission_type: MissionType) -> bool:
    # MAVLink 1 peers cannot carry mission_type (it is an extension): they mean MISSION.
    return int(getattr(msg, "mission_type", 0)) == int(mission_type)


class MissionClient:
    """Mission protocol client for one vehicle over a :class:`Transport`.

    Parameters
    ----------
    transport : Transport
    target_system : int
        The vehicle's MAVLink system id.
    target_component : int
        Its autopilot component id (default 1, MAV_COMP_ID_AUTOPILOT1).
    timeout_s : float
        Wait for each reply before re-sending (s); the spec's default 1.5 s.
    retries : int
        Re-sends in a row without progress before giving up (default 5).
    firmware, vehicle : Firmware, VehicleKind, optional
        Used by :meth:`upload_verified` to compare the read-back within the firmware's storage
        rules (:mod:`gcs_planner.link.firmware_rules`).
    max_restarts : int
        Times an upload may be restarted with MISSION_COUNT (see :meth:`upload`).
    rerequest_s : float, optional
        Download re-request interval (see :data:`RE_REQUEST_S`); the per-item budget stays
        ``timeout_s * (retries + 1)``.
    """

    def __init__(
        self,
        transport: Transport,
        target_system: int,
        target_component: int = 1,
        *,
        timeout_s: float = 1.5,
        retries: int = 5,
        firmware: Firmware | None = None,
        observer: Callable[[object], None] | None = None,
        vehicle: VehicleKind | None = None,
        max_restarts: int = 2,
        rerequest_s: float | None = None,
    ) -> None:
        if not timeout_s > 0:
            raise ConfigError(f"timeout_s: expected > 0 s, got {timeout_s!r}")
        if int(retries) < 0:
            raise ConfigError(f"retries: expected >= 0, got {retries!r}")
        self.transport = transport
        self.target_system = int(target_system)
        self.target_component = int(target_component)
        self.timeout_s = float(timeout_s)
        self.retries = int(retries)
        #: Transfers restarted with MISSION_COUNT at most this often per upload.
        self.max_restarts = int(max_restarts)
        #: Silence (s) that ends a transfer's wait for the vehicle (see :data:`SILENCE_S`).
        self.silence_s = max(SILENCE_S, 2.0 * self.timeout_s)
        #: Download re-request interval (default ``min(timeout_s, RE_REQUEST_S)``).
        self.rerequest_s = (min(self.timeout_s, RE_REQUEST_S) if rerequest_s is None
                            else float(rerequest_s))
        if not self.rerequest_s > 0:
            raise ConfigError(f"rerequest_s: expected > 0 s, got {rerequest_s!r}")
        self.firmware = firmware
        self.vehicle = vehicle
        #: True when the last download got legacy MISSION_ITEM replies (float32 x/y).
        self.last_download_legacy = False
        self._rx = TargetReceiver(transport, target_system, target_component, observer=observer)

    @property
    def endpoint(self) -> str:
        return self.transport.endpoint

    def _now(self) -> float:
        return self.transport.clock.monotonic()

    def _give_up(self, what: str, extra: str = "") -> LinkError:
        return LinkError(
            f"no {what} from system {self.target_system} component {self.target_component} "
            f"after {self.retries} retries of {self.timeout_s:g} s{extra}",
            endpoint=self.endpoint,
        )

    # -- upload -------------------------------------------------------------------------------
    def upload(
        self,
        items: Sequence[MissionItem],
        mission_type: MissionType | None = None,
        progress: ProgressCallback | None = None,
        *,
        normalize_current: bool = True,
        firmware: Firmware | None = None,
    ) -> UploadResult:
        """Upload ``items`` (seq 0..n-1) as ``mission_type`` (default: the items' type).

        Returns an :class:`UploadResult` with ``verified=False`` once the vehicle ACKs
        MAV_MISSION_ACCEPTED.  ``progress(sent, total)`` is called each time a new item is sent.
        With ``normalize_current`` a mission (type MISSION) whose items do not have exactly one
        ``current=1`` is sent with seq 0 as the current item (MAVSDK and PX4 refuse otherwise).

        Every upload ends with a stated outcome:

        - The vehicle drives the transfer: each request is answered, items are never sent
          unasked (MAVSDK's server stores whatever item arrives, so an unasked duplicate would
          corrupt its mission), and the vehicle's own re-requests recover lost messages.
        - **Restart**: after two timeouts of total silence mid-transfer (a vehicle that rebooted
          has forgotten the transfer and stops requesting), or a MAV_MISSION_OPERATION_CANCELLED
          from the vehicle, the transfer is restarted with MISSION_COUNT (at most
          :attr:`max_restarts` times).
        - **Uncertain end**: when every item was sent but the final MISSION_ACK does not come
          (the last item is re-sent meanwhile; an ACK lost on the way back is common), the
          mission is read back: if the vehicle holds exactly the upload, the result says so
          (``verified=True``, with a note); otherwise :class:`UploadUncertain` says what the
          vehicle holds.

        An upload whose read-back shows it did not take effect (the vehicle abandoned the
        transfer, its NACK lost) is uploaded again, at most :data:`UPLOAD_ATTEMPTS` times in
        all: the vehicle is known not to hold it, so a new transfer is safe.

        Raises
        ------
        UploadRejected
            The vehicle answered with a MAV_MISSION_RESULT error (code, name, item index).
        UploadUncertain
            Every item was sent, no MISSION_ACK came, and the read-back did not show the upload
            (it names what the vehicle holds, or that the read-back failed too).
        LinkError
            No answer after the retries, with how far the transfer got (the vehicle never
            received the whole mission).
        """
        for attempt in range(1, UPLOAD_ATTEMPTS + 1):
            try:
                return self._upload_once(items, mission_type, progress, normalize_current,
                                         firmware)
            except UploadUncertain as exc:
                if exc.readback is None or attempt == UPLOAD_ATTEMPTS:
                    raise
                log.warning("%s; uploading again (attempt %d of %d)", exc, attempt + 1,
                            UPLOAD_ATTEMPTS)
        raise AssertionError("unreachable")

    def _upload_once(self, items: Sequence[MissionItem], mission_type: MissionType | None,
                     progress: ProgressCallback | None, normalize_current: bool,
                     firmware: Firmware | None) -> UploadResult:
        """One upload attempt of :meth:`upload` (its outcomes and errors, without the retry)."""
        items = tuple(items)
        mtype = self._check_items(items, mission_type)
        notes: list[str] = []
        if (normalize_current and mtype == MissionType.MISSION and items
                and sum(i.current for i in items) != 1):
            items = tuple(i.with_seq(i.seq, current=1 if i.seq == 0 else 0) for i in items)
            notes.append("current flag normalised: seq 0 is the current item")
            log.info("mission had %s current items; seq 0 made current",
                     "no" if not any(i.current for i in items) else "several")
        mav = self.transport.mav
        ts, tc = self.target_system, self.target_component
        count = len(items)
        start_s = self._now()
        sent: set[int] = set()
        last_seq: int | None = None
        # MAV_MISSION_INVALID_SEQUENCE mid-transfer is not the end: ArduPilot NACKs every item it
        # did not ask for (a link duplicate, an answer to a stale request) and keeps requesting.
        # It is remembered, and reported if the transfer then dies.
        seq_nack: int | None = None
        early_ack = False
        retries_total = 0
        misses = 0       # timeouts in a row without progress (or a re-request)
        heard_s = self._now()   # last transfer message from the vehicle
        rerequests: dict[int, int] = {}
        restarts = 0
        duplicates = 0
        legacy = False

        def send_count() -> None:
            self.transport.send(mav.mission_count_encode(ts, tc, count, int(mtype)))

        def restart(why: str) -> None:
            nonlocal last_seq, heard_s, restarts, seq_nack, early_ack, misses
            restarts += 1
            log.info("restarting the %s upload with MISSION_COUNT: %s", mtype.name, why)
            notes.append(f"transfer restarted with MISSION_COUNT ({why})")
            sent.clear()
            last_seq, seq_nack, early_ack, misses = None, None, False, 0
            heard_s = self._now()
            send_count()

        log.info("uploading %d %s items to %d/%d", count, mtype.name, ts, tc)
        send_count()
        deadline_s = self._now() + self.timeout_s
        while True:
            msg = self._rx.wait_for(
                ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), deadline_s,
                accept=lambda m: _same_type(m, mtype),
            )
            if msg is None:
                misses += 1
                retries_total += 1
                silent = self._now() - heard_s >= self.silence_s
                all_sent = count > 0 and len(sent) == count
                if (all_sent or early_ack) and (silent or misses > self.retries):
                    # An early ACCEPTED (after a restart, the vehicle finished the earlier
                    # transfer of these same items) also leaves what it holds to the read-back.
                    # every item went out and the vehicle went quiet: the final ACK was lost,
                    # or the vehicle is gone.  Find out what it holds.
                    return self._outcome_without_ack(items, mtype, notes, start_s,
                                                     retries_total, duplicates, legacy,
                                                     firmware or self.firmware,
                                                     sent=len(sent) if not all_sent else None)
                if misses > self.retries and seq_nack is not None:
                    code = mavlink.MAV_MISSION_INVALID_SEQUENCE
                    raise UploadRejected(
                        f"vehicle rejected the {mtype.name.lower()} upload: "
                        f"{mission_result_text(code)}, then stopped requesting "
                        f"({len(sent)}/{count} items sent; the vehicle did not receive the "
                        "whole mission)",
                        result_code=code, result_name=mission_result_name(code),
                        item_index=seq_nack, endpoint=self.endpoint,
                    )
                if misses > self.retries:
                    if not sent and last_seq is None:
                        raise self._give_up("MISSION_REQUEST", f" ({restarts} restarts); nothing "
                                            "was uploaded (the vehicle never requested an item)"
                                            if restarts else
                                            "; nothing was uploaded (the vehicle never "
                                            "requested an item)")
                    raise self._give_up(
                        "next MISSION_REQUEST",
                        f" ({len(sent)}/{count} items sent); the upload did not complete: the "
                        "vehicle did not receive the whole mission")
                if last_seq is None:
                    log.info("no request yet: re-sending MISSION_COUNT (retry %d)", misses)
                    send_count()
                elif all_sent:
                    # the final ACK may be lost: a vehicle that stored the list ACKs again
                    log.info("no MISSION_ACK: re-sending the last item %d (retry %d)",
                             count - 1, misses)
                    self.transport.send(_item_to_msg(mav, items[count - 1], ts, tc))
                elif silent and restarts < self.max_restarts:
                    restart(f"the vehicle went silent after {len(sent)}/{count} items, "
                            "e.g. it rebooted")
                else:
                    log.info("timeout waiting for the next request after item %s (retry %d): "
                             "waiting for the vehicle to re-request", last_seq, misses)
                deadline_s = self._now() + self.timeout_s
                continue
            heard_s = self._now()
            mtype_name = msg.get_type()
            if mtype_name == "MISSION_ACK":
                code = int(msg.type)
                if code == mavlink.MAV_MISSION_ACCEPTED:
                    if len(sent) < count:
                        # a stale or duplicated ACK of an earlier transfer: not this one's end
                        log.warning("ignoring MISSION_ACK(ACCEPTED) after %d/%d items",
                                    len(sent), count)
                        early_ack = True
                        continue
                    break
                if code == mavlink.MAV_MISSION_INVALID_SEQUENCE:
                    log.info("vehicle NACKed an item as out of sequence (after item %s): "
                             "waiting for its next request", last_seq)
                    seq_nack = last_seq
                    continue
                if (code == mavlink.MAV_MISSION_OPERATION_CANCELLED
                        and restarts < self.max_restarts):
                    # the vehicle's own transfer timer ran out: start again
                    restart(f"the vehicle cancelled after {len(sent)}/{count} items")
                    deadline_s = self._now() + self.timeout_s
                    continue
                name = mission_result_name(code)
                raise UploadRejected(
                    f"vehicle rejected the {mtype.name.lower()} upload: {mission_result_text(code)}"
                    + (f" (MAV_CMD {items[last_seq].command})" if last_seq is not None else ""),
                    result_code=code, result_name=name, item_index=last_seq,
                    endpoint=self.endpoint,
                )
            # a request
            seq = int(msg.seq)
            if mtype_name == "MISSION_REQUEST":
                legacy = True
            if not 0 <= seq < count:
                log.warning("vehicle requested item %d of %d: ignored", seq, count)
                continue
            self.transport.send(_item_to_msg(mav, items[seq], ts, tc))
            last_seq = seq
            if seq in sent:
                duplicates += 1
                rerequests[seq] = rerequests.get(seq, 0) + 1
                if rerequests[seq] <= MAX_REREQUESTS_PER_ITEM:
                    # the vehicle is alive and asking: our answer (or its request) was lost
                    misses = 0
                    deadline_s = self._now() + self.timeout_s
                continue
            sent.add(seq)
            misses = 0
            deadline_s = self._now() + self.timeout_s
            if progress is not None:
                progress(len(sent), count)
        return UploadResult(
            mission_type=mtype, count=count, verified=False, items=items,
            retries=retries_total, duplicate_requests=duplicates, legacy_requests=legacy,
            duration_s=self._now() - start_s, endpoint=self.endpoint, notes=tuple(notes),
        )

    def _outcome_without_ack(self, items, mtype, notes, start_s, retries_total, duplicates,
                             legacy, firmware, *, sent: int | None = None) -> UploadResult:
        """The transfer's end is unknown: read back and say what the vehicle holds.

        Either every item was sent and no final MISSION_ACK came (``sent`` None), or the vehicle
        ACKed MAV_MISSION_ACCEPTED after only ``sent`` items of a restarted transfer (it finished
        the earlier transfer of these same items) and then stopped requesting."""
        count = len(items)
        log.info("%s upload's end unknown: reading back what the vehicle holds", mtype.name)
        what = (f"no MISSION_ACK after all {count}/{count} {mtype.name.lower()} items were "
                "sent" if sent is None else
                f"the vehicle acknowledged the {mtype.name.lower()} upload after only "
                f"{sent}/{count} items of a restarted transfer and stopped requesting")
        try:
            readback = self.download(mtype)
        except LinkError as exc:
            raise UploadUncertain(
                f"{what}, and the read-back failed too ({exc}); what the vehicle holds is "
                "unknown: check it before flying", endpoint=self.endpoint) from exc
        mismatches = compare_items(items, readback, firmware=firmware or self.firmware,
                                   vehicle=self.vehicle, tolerances=DEFAULT_TOLERANCES,
                                   float32_xy=self.last_download_legacy)
        if mismatches:
            shown = "; ".join(str(m) for m in mismatches[:3])
            raise UploadUncertain(
                f"{what}; the read-back shows the vehicle holds {len(readback)} items that "
                f"differ from the upload ({shown}): the upload did not take effect",
                endpoint=self.endpoint, readback=readback)
        notes.append(("the final MISSION_ACK was lost" if sent is None else
                      "the vehicle completed an earlier transfer of these items") +
                     "; the read-back shows the vehicle holds exactly the uploaded items")
        return UploadResult(
            mission_type=mtype, count=count, verified=True, items=items, readback=readback,
            retries=retries_total, duplicate_requests=duplicates, legacy_requests=legacy,
            duration_s=self._now() - start_s, endpoint=self.endpoint, notes=tuple(notes),
        )

    def _check_items(self, items: tuple[MissionItem, ...], mission_type) -> MissionType:
        mtype = MissionType(int(mission_type)) if mission_type is not None else (
            items[0].mission_type if items else MissionType.MISSION)
        for i, item in enumerate(items):
            if not isinstance(item, MissionItem):
                raise ConfigError(f"items[{i}]: expected MissionItem, got {type(item).__name__}")
            if item.seq != i:
                raise ConfigError(f"items[{i}]: seq is {item.seq}, expected {i}")
            if item.mission_type != mtype:
                raise ConfigError(
                    f"items[{i}]: mission_type {item.mission_type.name}, expected {mtype.name}"
                )
        if len(items) > 65535:
            raise ConfigError(f"items: at most 65535 items, got {len(items)}")
        return mtype

    # -- download -----------------------------------------------------------------------------
    def download(self, mission_type: MissionType = MissionType.MISSION) -> tuple[MissionItem, ...]:
        """Read the vehicle's list of ``mission_type``.  A vehicle that goes silent inside the
        transfer (an item unanswered for the whole retry budget) is asked again with a new
        MISSION_REQUEST_LIST, at most :data:`DOWNLOAD_RESTARTS` times, from the item that did
        not come (the whole list when the count changed).

        Raises
        ------
        LinkError
            No answer after the retries and restarts, or the vehicle NACKed the request.
        """
        mtype = MissionType(int(mission_type))
        mav = self.transport.mav
        ts, tc = self.target_system, self.target_component
        def accept_count(m) -> bool:
            if not _same_type(m, mtype):
                return False
            # ACCEPTED / INVALID_SEQUENCE ACKs here are leftovers of an earlier transfer
            return m.get_type() == "MISSION_COUNT" or int(m.type) not in _STALE_ACKS

        count_msg = self._request_with_retries(
            lambda: self.transport.send(mav.mission_request_list_encode(ts, tc, int(mtype))),
            ("MISSION_COUNT", "MISSION_ACK"), accept=accept_count, what="MISSION_COUNT",
        )
        if count_msg.get_type() == "MISSION_ACK":
            code = int(count_msg.type)
            raise LinkError(
                f"vehicle refused the {mtype.name.lower()} download: "
                f"{mission_result_text(code)} ({mission_result_name(code)})",
                endpoint=self.endpoint,
            )
        count = int(count_msg.count)
        items: list[MissionItem] = []
        self.last_download_legacy = False
        restarts = 0
        while True:
            try:
                for seq in range(len(items), count):
                    items.append(self._download_item(seq, count, mtype))
                break
            except _ItemSilence as exc:
                # the vehicle went silent inside the transfer (MAVSDK's server, for one, ends a
                # transfer by itself after its own timeouts and then ignores its requests): a
                # new transfer, asking from the item that did not come (same count) or afresh
                if restarts >= DOWNLOAD_RESTARTS:
                    raise LinkError(str(exc), endpoint=self.endpoint) from None
                restarts += 1
                log.warning("%s; restarting the download (%d of %d)", exc, restarts,
                            DOWNLOAD_RESTARTS)
                count_msg = self._request_with_retries(
                    lambda: self.transport.send(
                        mav.mission_request_list_encode(ts, tc, int(mtype))),
                    ("MISSION_COUNT", "MISSION_ACK"), accept=accept_count, what="MISSION_COUNT")
                if count_msg.get_type() == "MISSION_ACK":
                    raise LinkError(f"{exc}; the restarted download was refused: "
                                    f"{mission_result_name(int(count_msg.type))}",
                                    endpoint=self.endpoint) from None
                if int(count_msg.count) != count:
                    count, items = int(count_msg.count), []
        self.transport.send(
            mav.mission_ack_encode(ts, tc, mavlink.MAV_MISSION_ACCEPTED, int(mtype)))
        return tuple(items)

    def _download_item(self, seq: int, count: int, mtype: MissionType) -> MissionItem:
        """Request item ``seq`` until it comes (an error NACK is reported if the retries run
        out after one; a single INVALID_SEQUENCE may be a leftover of the upload)."""
        mav = self.transport.mav
        ts, tc = self.target_system, self.target_component
        nack: int | None = None

        def accept(m) -> bool:
            if not _same_type(m, mtype):
                return False
            if m.get_type() == "MISSION_ACK":
                return int(m.type) != mavlink.MAV_MISSION_ACCEPTED
            return int(m.seq) == seq

        budget_end_s = self._now() + self.timeout_s * (self.retries + 1)
        attempt = 0
        while True:
            self.transport.send(mav.mission_request_int_encode(ts, tc, seq, int(mtype)))
            deadline_s = min(self._now() + self.rerequest_s, budget_end_s)
            while True:
                msg = self._rx.wait_for(("MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_ACK"),
                                        deadline_s, accept=accept)
                if msg is None:
                    break
                if msg.get_type() == "MISSION_ACK":
                    nack = int(msg.type)
                    if nack != mavlink.MAV_MISSION_INVALID_SEQUENCE:
                        break
                    continue
                if msg.get_type() == "MISSION_ITEM":
                    self.last_download_legacy = True
                try:
                    return item_from_msg(msg, mtype)
                except ConfigError as exc:
                    raise LinkError(f"vehicle sent an invalid item {seq}: {exc}",
                                    endpoint=self.endpoint) from exc
            if nack is not None and nack != mavlink.MAV_MISSION_INVALID_SEQUENCE:
                break
            if self._now() >= budget_end_s - 1e-9:
                break
            attempt += 1
            log.info("no item %d/%d yet: re-requesting (%d)", seq, count, attempt)
        if nack is not None:
            raise LinkError(
                f"vehicle ended the {mtype.name.lower()} download at item {seq}/{count}: "
                f"{mission_result_text(nack)} ({mission_result_name(nack)})",
                endpoint=self.endpoint)
        raise _ItemSilence(str(self._give_up(f"MISSION_ITEM_INT {seq}/{count}",
                                             f" (re-requested every {self.rerequest_s:g} s)")))

    def _request_with_retries(self, send, types, *, accept, what: str):
        send()
        for attempt in range(self.retries + 1):
            msg = self._rx.wait_for(types, self._now() + self.timeout_s, accept=accept)
            if msg is not None:
                return msg
            if attempt < self.retries:
                log.info("timeout waiting for %s: re-sending (retry %d)", what, attempt + 1)
                send()
        raise self._give_up(what)

    # -- verified upload ------------------------------------------------------------------------
    def upload_verified(
        self,
        items: Sequence[MissionItem],
        mission_type: MissionType | None = None,
        progress: ProgressCallback | None = None,
        *,
        firmware: Firmware | None = None,
        vehicle: VehicleKind | None = None,
        tolerances: Tolerances = DEFAULT_TOLERANCES,
        normalize_current: bool = True,
    ) -> UploadResult:
        """Upload, download again and compare item by item; ``verified=True`` only if equal.

        Raises
        ------
        ReadbackMismatch
            The read-back differs (``.mismatches`` lists each difference).
        UploadRejected, LinkError
            As :meth:`upload` / :meth:`download`.
        """
        result = self.upload(items, mission_type, progress, normalize_current=normalize_current,
                             firmware=firmware)
        if result.verified and result.readback is not None:
            return result  # the final ACK was lost and the read-back already matched
        readback = self.download(result.mission_type)
        fw, kind = firmware or self.firmware, vehicle or self.vehicle
        mismatches = compare_items(
            result.items, readback, firmware=fw, vehicle=kind, tolerances=tolerances,
            float32_xy=self.last_download_legacy)
        if mismatches:
            shown = "; ".join(str(m) for m in mismatches[:5])
            more = f" (+{len(mismatches) - 5} more)" if len(mismatches) > 5 else ""
            raise ReadbackMismatch(
                f"{result.mission_type.name.lower()} read back from the vehicle differs from "
                f"the upload: {shown}{more}",
                mismatches=mismatches, endpoint=self.endpoint,
            )
        from dataclasses import replace

        notes = result.notes + tuple(storage_notes(result.items, firmware=fw, vehicle=kind))
        return replace(result, verified=True, readback=readback, notes=notes)

    # -- clear / set current ------------------------------------------------------------------
    def clear_all(self, mission_type: MissionType = MissionType.MISSION) -> None:
        """MISSION_CLEAR_ALL for ``mission_type``; waits for MISSION_ACK.

        Raises
        ------
        UploadRejected
            The vehicle NACKed the clear.
        LinkError
            No answer after the retries.
        """
        mtype = int(mission_type)
        mav = self.transport.mav
        ack = self._request_with_retries(
            lambda: self.transport.send(
                mav.mission_clear_all_encode(self.target_system, self.target_component, mtype)),
            ("MISSION_ACK",),
            accept=lambda m: int(getattr(m, "mission_type", 0)) == mtype,
            what="MISSION_ACK for MISSION_CLEAR_ALL",
        )
        code = int(ack.type)
        if code != mavlink.MAV_MISSION_ACCEPTED:
            raise UploadRejected(
                f"vehicle refused to clear: {mission_result_text(code)}",
                result_code=code, result_name=mission_result_name(code), endpoint=self.endpoint,
            )

    def set_current(self, seq: int, *, use_command: bool = False) -> None:
        """Make ``seq`` the current mission item.

        With MISSION_SET_CURRENT (default) waits for MISSION_CURRENT reporting ``seq``; with
        ``use_command`` sends MAV_CMD_DO_SET_MISSION_CURRENT (224) and waits for its COMMAND_ACK.

        Raises
        ------
        LinkError
            No confirmation after the retries, or the command was refused.
        """
        seq = int(seq)
        if not 0 <= seq < 65536:
            raise ConfigError(f"seq: expected 0..65535, got {seq}")
        mav = self.transport.mav
        ts, tc = self.target_system, self.target_component
        if use_command:
            from gcs_planner.link.vehicle import send_command

            send_command(self.transport, ts, tc, mavlink.MAV_CMD_DO_SET_MISSION_CURRENT,
                         (float(seq), 0, 0, 0, 0, 0, 0), timeout_s=self.timeout_s,
                         retries=self.retries)
            return
        self._request_with_retries(
            lambda: self.transport.send(mav.mission_set_current_encode(ts, tc, seq)),
            ("MISSION_CURRENT",), accept=lambda m: int(m.seq) == seq,
            what=f"MISSION_CURRENT {seq}",
        )
