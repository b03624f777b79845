#!/usr/bin/env python3
"""An independent MAVLink peer: pymavlink plays PX4 towards `px4-cas run`.

Written against pymavlink (not the mavlink crate the daemon uses), so it checks the daemon's
wire behaviour with a second implementation of the protocol. It starts the daemon on a free
127.0.0.1 port (killed and reaped on every exit path), talks first as PX4's onboard link does,
flies a point mass (mission: North at 1 m/s; OFFBOARD: towards the setpoint at 1 m/s), injects
two head-on intruders as ADSB_VEHICLE, and checks:

  1. the daemon's HEARTBEAT (onboard controller, MAV_AUTOPILOT_INVALID, component 191);
  2. setpoints stream at >= 10 Hz before the OFFBOARD request;
  3. the mode command's fields (DO_SET_MODE, param1 1, param2 6, param3 0, target 1/1);
  4. release to AUTO.MISSION (DO_SET_MODE 1, 4, 4) once the first intruder is clear;
  5. fallback to AUTO.MISSION within 1.5 s when the peer stops sending position while the
     daemon holds OFFBOARD for the second intruder;
  6. MAVLink 2 signing both ways: the link runs with `signing = "require"` and a shared key,
     pymavlink signs everything it sends and accepts only validly signed frames, every
     HEARTBEAT of the daemon verified, and the daemon's `run --json` counters show every
     pymavlink frame accepted (none unsigned, badly signed or replayed);
  7. the start-up check of PX4's failsafe settings: the daemon reads COM_OBL_RC_ACT,
     COM_OF_LOSS_T and NAV_TRAFF_AVOID (PARAM_REQUEST_READ, answered as PX4 does, integers
     bytewise) and SYS_STATUS (no RC, as on SITL); on 5 (Hold) it says nothing of them and
     flies; restarted on PX4's default 0 it announces itself as passive, warns in a text of
     more than 120 characters that arrives whole (MAVLink 2 chunks), and commands nothing
     with an intruder in range;
  8. Remote ID as a traffic source: restarted once more, with an intruder known only by
     Remote ID (OPEN_DRONE_ID_LOCATION at 2 Hz, OPEN_DRONE_ID_BASIC_ID at 1 Hz, from a
     transmitter with a 6-byte MAC, as a Remote ID receiver reports it), the daemon requests
     OFFBOARD, and its `run --json` counters show every Remote ID frame taken (none refused
     by the traffic table, none ignored by the link).

Usage: px4_peer.py PX4_CAS_BINARY REPO_ROOT. Prints "N passed, M failed"; exit 1 on failure.
"""

import json
import math
import os
import socket
import struct
import subprocess
import sys
import tempfile
import time

os.environ["MAVLINK20"] = "1"  # before the import: pymavlink sends MAVLink 1 otherwise
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mav  # noqa: E402

LAT0, LON0, ALT0_M = 47.3977446, 8.5455937, 489.109
R_M = 6371000.0
OFFBOARD, MISSION = (6, 0), (4, 4)
DEADLINE_S = 45.0
KEY = b"px4-cas pymavlink peer: 32 bytes"
assert len(KEY) == 32


def geodetic(north_m, east_m):
    lat = LAT0 + math.degrees(north_m / R_M)
    lon = LON0 + math.degrees(east_m / (R_M * math.cos(math.radians(LAT0))))
    return int(round(lat * 1e7)), int(round(lon * 1e7))


def free_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class Peer:
    def __init__(self, port):
        self.link = mavutil.mavlink_connection(
            "udpout:127.0.0.1:%d" % port, source_system=1, source_component=1, dialect="common"
        )
        # Sign what we send; without an allow_unsigned_callback, drop unsigned and badly
        # signed frames.
        self.link.setup_signing(KEY, sign_outgoing=True)
        self.mode = MISSION
        self.north_m, self.east_m, self.yaw = 0.0, 0.0, 0.0
        self.setpoint = None  # (t, north, east, yaw)
        self.setpoints = []  # receive times
        self.commands = []  # (t, COMMAND_LONG)
        self.heartbeats = []  # (sysid, compid, msg)
        self.texts = []  # (t, whole text), chunked STATUSTEXTs put back together here
        self.chunks = {}  # (sysid, compid, id) -> [next chunk_seq, text so far]
        self.modes = [(0.0, MISSION)]
        # PX4's failsafe settings as it answers PARAM_REQUEST_READ; (name, t) of each request.
        self.params = {"COM_OBL_RC_ACT": 5, "COM_OF_LOSS_T": 1.0, "NAV_TRAFF_AVOID": 1}
        self.param_requests = []

    def send(self, msg):
        try:
            self.link.mav.send(msg)
        except OSError:
            pass  # refused until the daemon has bound its port: PX4 keeps sending too

    def receive(self, now):
        while True:
            m = self.link.recv_match(blocking=False)
            if m is None:
                return
            kind = m.get_type()
            if kind == "SET_POSITION_TARGET_LOCAL_NED":
                self.setpoint = (now, m.x, m.y, m.yaw)
                self.setpoints.append(now)
            elif kind == "COMMAND_LONG" and m.command == mav.MAV_CMD_DO_SET_MODE:
                self.commands.append((now, m))
                target = (int(m.param2), int(m.param3))
                streaming = self.setpoint is not None and now - self.setpoint[0] < 0.5
                if target != OFFBOARD or streaming:
                    self.mode = target
                    self.modes.append((now, target))
                self.send(
                    self.link.mav.command_ack_encode(
                        mav.MAV_CMD_DO_SET_MODE,
                        mav.MAV_RESULT_ACCEPTED,
                        0,
                        0,
                        m.get_srcSystem(),
                        m.get_srcComponent(),
                    )
                )
            elif kind == "PARAM_REQUEST_READ":
                name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
                self.param_requests.append((name, now, m.target_system, m.target_component, m.param_index))
                if name in self.params:
                    self.send(self.param_value(name))
            elif kind == "HEARTBEAT":
                self.heartbeats.append((m.get_srcSystem(), m.get_srcComponent(), m))
            elif kind == "STATUSTEXT":
                self.statustext(now, m)

    def statustext(self, now, m):
        """MAVLink 2 chunking as the message definition gives it (pymavlink leaves it to
        us): id 0 is a whole text; otherwise chunks share the id, chunk_seq counts from 0,
        and a chunk with a null (shorter than 50 bytes) is the last."""
        if m.id == 0:
            self.texts.append((now, m.text))
            return
        key = (m.get_srcSystem(), m.get_srcComponent(), m.id)
        seq, text = self.chunks.pop(key, [0, ""])
        if m.chunk_seq != seq:
            return  # a chunk was lost: the text is dropped
        text += m.text
        if len(m.text.encode()) < 50:
            self.texts.append((now, text))
        else:
            self.chunks[key] = [seq + 1, text]

    def param_value(self, name):
        """PARAM_VALUE as PX4 sends it: an integer's bytes in the float's place (PX4 declares
        MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), COM_OF_LOSS_T a real float."""
        names = sorted(self.params)
        value = self.params[name]
        if isinstance(value, int):
            encoded = struct.unpack("<f", struct.pack("<i", value))[0]
            kind = mav.MAV_PARAM_TYPE_INT32
        else:
            encoded, kind = value, mav.MAV_PARAM_TYPE_REAL32
        return self.link.mav.param_value_encode(
            name.encode(), encoded, kind, len(names), names.index(name)
        )

    def beat(self):
        """What PX4 sends once a second here: HEARTBEAT, SYS_STATUS and HOME_POSITION."""
        self.send(self.heartbeat())
        self.send(self.sys_status())
        lat, lon = geodetic(0.0, 0.0)
        self.send(
            self.link.mav.home_position_encode(
                lat, lon, int(ALT0_M * 1000), 0, 0, 0, [1, 0, 0, 0], 0, 0, 0
            )
        )

    def sys_status(self):
        """SYS_STATUS with the sensor words PX4 SITL sent (../shared/fixtures): the RC
        receiver enabled, neither present nor healthy: no RC."""
        return self.link.mav.sys_status_encode(
            0x0300402F, 0x0301402F, 0x0320883F, 0, 12000, -1, -1, 0, 0, 0, 0, 0, 0
        )

    def fly(self, dt):
        if self.mode == MISSION:
            self.north_m += dt
            self.yaw = 0.0
        elif self.mode == OFFBOARD and self.setpoint:
            _, n, e, yaw = self.setpoint
            dn, de = n - self.north_m, e - self.east_m
            d = math.hypot(dn, de)
            if d > 1e-6:
                step = min(dt, d)
                self.north_m += dn / d * step
                self.east_m += de / d * step
            self.yaw = yaw

    def heartbeat(self):
        main, sub = self.mode
        return self.link.mav.heartbeat_encode(
            mav.MAV_TYPE_QUADROTOR,
            mav.MAV_AUTOPILOT_PX4,
            mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_SAFETY_ARMED,
            (sub << 24) | (main << 16),
            mav.MAV_STATE_ACTIVE,
        )

    def position(self, now_ms):
        lat, lon = geodetic(self.north_m, self.east_m)
        yield self.link.mav.global_position_int_encode(
            now_ms, lat, lon, int((ALT0_M + 10.0) * 1000), 10000, 0, 0, 0, 0
        )
        yield self.link.mav.local_position_ned_encode(
            now_ms, self.north_m, self.east_m, -10.0, 0, 0, 0
        )
        yield self.link.mav.attitude_encode(now_ms, 0, 0, self.yaw, 0, 0, 0)


def adsb(peer, icao, north_m, east_m):
    lat, lon = geodetic(north_m, east_m)
    flags = (
        mav.ADSB_FLAGS_VALID_COORDS
        | mav.ADSB_FLAGS_VALID_ALTITUDE
        | mav.ADSB_FLAGS_VALID_HEADING
        | mav.ADSB_FLAGS_VALID_VELOCITY
    )
    return peer.link.mav.adsb_vehicle_encode(
        icao, lat, lon, mav.ADSB_ALTITUDE_TYPE_GEOMETRIC, int((ALT0_M + 10.0) * 1000),
        18000, 100, 0, b"INTRUDR%d" % (icao & 0xF), mav.ADSB_EMITTER_TYPE_UAV, 0, flags, 0
    )


RID_MAC = [0x02, 0x58, 0x00, 0x00, 0x01, 0x00] + [0] * 14


def remote_id_location(peer, north_m, east_m, t):
    """OPEN_DRONE_ID_LOCATION of an aircraft flying South at 1 m/s, heard from RID_MAC: the
    common dialect's units (1e-7 deg, cdeg, cm/s, m, s after the hour)."""
    lat, lon = geodetic(north_m, east_m)
    return peer.link.mav.open_drone_id_location_encode(
        0, 0, RID_MAC, mav.MAV_ODID_STATUS_AIRBORNE, 18000, 100, 0, lat, lon,
        -1000.0, ALT0_M + 10.0 + 48.0, mav.MAV_ODID_HEIGHT_REF_OVER_TAKEOFF, 10.0,
        mav.MAV_ODID_HOR_ACC_3_METER, mav.MAV_ODID_VER_ACC_10_METER, mav.MAV_ODID_VER_ACC_UNKNOWN,
        mav.MAV_ODID_SPEED_ACC_1_METERS_PER_SECOND, round(t % 3600.0, 1),
        mav.MAV_ODID_TIME_ACC_0_1_SECOND,
    )


def remote_id_basic_id(peer):
    serial = list(b"1596A0000PEER1") + [0] * 6
    return peer.link.mav.open_drone_id_basic_id_encode(
        0, 0, RID_MAC, mav.MAV_ODID_ID_TYPE_SERIAL_NUMBER,
        mav.MAV_ODID_UA_TYPE_HELICOPTER_OR_MULTIROTOR, serial,
    )


def remote_id_only(peer):
    """AUTO.MISSION North at 1 m/s, an intruder 16 m ahead, 1 m East, flying South at 1 m/s,
    heard only by Remote ID; until the daemon has taken OFFBOARD and handed back to the
    mission once the intruder is past (at most 30 s), so that SIGTERM finds it idle."""
    start = last = time.monotonic()
    next_beat = next_location = next_basic_id = start
    intruder = [16.0, 1.0]
    while time.monotonic() - start < 30.0:
        now = time.monotonic()
        t = now - start
        peer.fly(now - last)
        intruder[0] -= now - last
        last = now
        for m in peer.position(int(t * 1000)):
            peer.send(m)
        if now >= next_beat:
            next_beat += 1.0
            peer.beat()
        if now >= next_basic_id:
            next_basic_id += 1.0
            peer.send(remote_id_basic_id(peer))
        if now >= next_location:
            next_location += 0.5
            peer.send(remote_id_location(peer, intruder[0], intruder[1], time.time()))
        peer.receive(t)
        if peer.mode == MISSION and any(m == OFFBOARD for _, m in peer.modes):
            break
        time.sleep(0.02)


def check_remote_id(peer, summary, check):
    requests = [c for _, c in peer.commands if (int(c.param2), int(c.param3)) == OFFBOARD]
    check(
        "an intruder known only by Remote ID: OFFBOARD requested and taken, then handed back",
        bool(requests) and any(m == OFFBOARD for _, m in peer.modes) and peer.mode == MISSION,
        "%d OFFBOARD requests, modes %s" % (len(requests), peer.modes),
    )
    rejected = (summary or {}).get("rejected")
    link = (summary or {}).get("links", [{}])[0]
    check(
        "every Remote ID frame taken: nothing refused by the table, none ignored",
        rejected is not None
        and all(n == 0 for k, n in rejected.items() if k != "first_sight_close")
        and link.get("ignored_traffic") == 0
        and link.get("accepted") == link.get("received"),
        "rejected %s, link %s" % (rejected, link),
    )


def config(root, port, recorder, key_file):
    # The shipped configuration (the 3-D policy). The point mass flies the setpoints' North
    # and East only and reports the mission's height: the protocol is checked, not climbs.
    text = open(os.path.join(root, "config", "px4-cas.toml")).read()
    for old, new in [
        ("udpin:127.0.0.1:14540", "udpin:127.0.0.1:%d" % port),
        ("/tmp/px4-cas-flight.jsonl", recorder),
        ('signing = "off"', 'signing = "require"'),
        ('key_file = ""', 'key_file = "%s"' % key_file),
    ]:
        assert old in text, old
        text = text.replace(old, new)
    return text


def session(binary, root, path, log, peer, fly):
    """Runs `px4-cas run` against `peer` while `fly(peer)` runs, then SIGTERM; returns its
    `--json` summary (None if it did not exit 0). The daemon is reaped on every path."""
    stderr = open(log, "w")
    daemon = subprocess.Popen(
        [binary, "run", "--json", "--config", path],
        cwd=root,
        stdout=subprocess.PIPE,
        stderr=stderr,
    )
    summary = None
    try:
        fly(peer)
    finally:
        daemon.terminate()
        # Hear its last words while it hands back and exits (bounded).
        until = time.monotonic() + 5.0
        while daemon.poll() is None and time.monotonic() < until:
            peer.receive(time.monotonic())
            time.sleep(0.02)
        peer.receive(time.monotonic())
        try:
            out, _ = daemon.communicate(timeout=5)
            summary = json.loads(out) if daemon.returncode == 0 else None
        except subprocess.TimeoutExpired:
            daemon.kill()
            daemon.wait()
        stderr.close()
    return summary


def main():
    binary, root = sys.argv[1], sys.argv[2]
    results = []

    def check(name, ok, detail=""):
        results.append(ok)
        print(("PASS " if ok else "FAIL ") + name + ("" if ok else ": " + detail))

    with tempfile.TemporaryDirectory() as tmp:
        port = free_port()
        path = os.path.join(tmp, "px4-cas.toml")
        key_file = os.path.join(tmp, "mavlink-key")
        with open(os.open(key_file, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600), "wb") as f:
            f.write(KEY)
        with open(path, "w") as f:
            f.write(config(root, port, os.path.join(tmp, "flight.jsonl"), key_file))
        logs = [
            os.path.join(tmp, "daemon.log"),
            os.path.join(tmp, "daemon.restarted.log"),
            os.path.join(tmp, "daemon.remote-id.log"),
        ]
        peer = Peer(port)
        summary = session(binary, root, path, logs[0], peer, lambda p: run(p, check))
        check_signing(peer, summary, check)
        check_texts(peer, check)
        check_settings_read(peer, check)
        # Restarted (same configuration and port) on a PX4 left at its default
        # COM_OBL_RC_ACT = 0 without an RC, an intruder 8 m ahead.
        again = Peer(port)
        again.params["COM_OBL_RC_ACT"] = 0
        restarted = session(binary, root, path, logs[1], again, passive_beside_an_intruder)
        check_refusal(again, check)
        found = (restarted or {}).get("px4_settings")
        check(
            "run --json reports the settings read and the hazard",
            found == {"COM_OBL_RC_ACT": 0.0, "COM_OF_LOSS_T": 1.0, "NAV_TRAFF_AVOID": 1.0,
                      "rc": False, "hazards": ["COM_OBL_RC_ACT"]},
            str(found),
        )
        # Restarted once more: the intruder is heard only by Remote ID.
        rid = Peer(port)
        rid_summary = session(binary, root, path, logs[2], rid, remote_id_only)
        check_remote_id(rid, rid_summary, check)
        if not all(results):
            for log in logs:
                print(open(log).read()[-3000:])
    passed = sum(results)
    print("%d passed, %d failed" % (passed, len(results) - passed))
    sys.exit(0 if all(results) else 1)


def check_settings_read(peer, check):
    asked = {name for name, _, ts, tc, index in peer.param_requests if (ts, tc, index) == (1, 1, -1)}
    check(
        "the three failsafe settings read by name from 1/1 (PARAM_REQUEST_READ)",
        asked == set(peer.params),
        str(peer.param_requests),
    )
    said = [t for _, t in peer.texts if "COM_OBL_RC_ACT" in t or "PX4 did not give" in t]
    check("COM_OBL_RC_ACT = 5 without RC: nothing said of the settings", not said, str(said))


def passive_beside_an_intruder(peer):
    """Five seconds in AUTO.MISSION, an intruder 8 m ahead flying at us, PX4 answering."""
    start = last = time.monotonic()
    next_beat = next_adsb = start
    intruder = [8.0, 1.0]
    while time.monotonic() - start < 5.0:
        now = time.monotonic()
        peer.fly(now - last)
        intruder[0] -= 0.5 * (now - last)
        last = now
        for m in peer.position(int((now - start) * 1000)):
            peer.send(m)
        if now >= next_beat:
            next_beat += 1.0
            peer.send(peer.heartbeat())
            peer.send(peer.sys_status())
        if now >= next_adsb:
            next_adsb += 0.5
            peer.send(adsb(peer, 0x4840D8, *intruder))
        peer.receive(now - start)
        time.sleep(0.02)


def check_refusal(peer, check):
    texts = [t for _, t in peer.texts]
    up = [t for t in texts if t.startswith("CAS: px4-cas up, ")]
    check(
        "restarted, the daemon announces itself as passive for PX4's settings",
        up == ["CAS: px4-cas up, passive: PX4 settings: COM_OBL_RC_ACT"],
        str(texts),
    )
    warning = (
        "CAS: PX4 COM_OBL_RC_ACT=0 (Position) without RC: losing px4-cas, PX4 descends blind "
        "and lands; set 5 (Hold); passive until then"
    )
    check(
        "COM_OBL_RC_ACT = 0 without RC: the %d-character warning arrives whole" % len(warning),
        len(warning) > 120 and texts.count(warning) == 1,
        str(texts),
    )
    check(
        "and nothing is commanded with the intruder in range",
        not peer.setpoints and not peer.commands,
        "%d setpoints, %d commands" % (len(peer.setpoints), len(peer.commands)),
    )


def run(peer, check):
    start = time.monotonic()
    last = start
    next_beat = next_adsb = start
    # Intruder 1: 16 m ahead, 1 m East, flying South at 1 m/s.
    intruders = {0x4840D6: [16.0, 1.0]}
    released_s = second_offboard_s = position_stopped_s = None
    while time.monotonic() - start < DEADLINE_S:
        now = time.monotonic()
        t = now - start
        peer.fly(now - last)
        for i in intruders.values():
            i[0] -= now - last
        last = now
        if position_stopped_s is None:
            for m in peer.position(int(t * 1000)):
                peer.send(m)
        if now >= next_beat:
            next_beat += 1.0
            peer.beat()
        if now >= next_adsb:
            next_adsb += 0.5
            for icao, (n, e) in intruders.items():
                peer.send(adsb(peer, icao, n, e))
        peer.receive(t)
        offboards = [ts for ts, m in peer.modes if m == OFFBOARD]
        if released_s is None and offboards and peer.mode == MISSION:
            released_s = t
            # Intruder 2, once the first encounter is over: 12 m ahead of us.
            intruders = {0x4840D7: [peer.north_m + 12.0, peer.east_m + 1.0]}
        if released_s is not None and second_offboard_s is None and peer.mode == OFFBOARD:
            second_offboard_s = t
        if second_offboard_s is not None and position_stopped_s is None and t > second_offboard_s + 1.0:
            position_stopped_s = t
        if position_stopped_s is not None and (peer.mode == MISSION or t > position_stopped_s + 3.0):
            break
        time.sleep(0.02)

    ours = [m for s, c, m in peer.heartbeats if (s, c) == (1, 191)]
    check(
        "daemon HEARTBEAT (onboard controller, autopilot INVALID, 1/191)",
        bool(ours)
        and all(
            m.type == mav.MAV_TYPE_ONBOARD_CONTROLLER and m.autopilot == mav.MAV_AUTOPILOT_INVALID
            for m in ours
        ),
        "%d heartbeats from 1/191" % len(ours),
    )
    requests = [(ts, c) for ts, c in peer.commands if (int(c.param2), int(c.param3)) == OFFBOARD]
    if requests:
        t_req = requests[0][0]
        before = [ts for ts in peer.setpoints if ts <= t_req]
        gaps = [b - a for a, b in zip(before, before[1:])]
        span = t_req - before[0] if before else 0.0
        rate = len(before) / span if span > 0 else 0.0
        check(
            "setpoints at >= 10 Hz before the OFFBOARD request",
            len(before) >= 3 and rate >= 9.5 and max(gaps or [1.0]) <= 0.15,
            "%d setpoints in %.3f s (%.1f Hz), gaps %s" % (len(before), span, rate, gaps),
        )
        c = requests[0][1]
        check(
            "DO_SET_MODE fields (param1 1, param2 6, param3 0, target 1/1)",
            (c.param1, c.param2, c.param3, c.target_system, c.target_component) == (1, 6, 0, 1, 1),
            str(c),
        )
    else:
        check("setpoints at >= 10 Hz before the OFFBOARD request", False, "no OFFBOARD request")
        check("DO_SET_MODE fields (param1 1, param2 6, param3 0, target 1/1)", False, "none")
    mission = [(ts, c) for ts, c in peer.commands if (c.param1, c.param2, c.param3) == (1, 4, 4)]
    check(
        "release to AUTO.MISSION after the first intruder",
        released_s is not None and any(ts <= released_s for ts, _ in mission),
        "released at %s, mission commands at %s" % (released_s, [ts for ts, _ in mission]),
    )
    fallback = [ts for ts, _ in mission if position_stopped_s is not None and ts > position_stopped_s]
    delay = fallback[0] - position_stopped_s if fallback else None
    check(
        "fallback to AUTO.MISSION within 1.5 s of the position stopping",
        delay is not None and delay <= 1.5,
        "second OFFBOARD at %s, position stopped at %s, fallback delay %s"
        % (second_offboard_s, position_stopped_s, delay),
    )
    if delay is not None:
        print("     (fallback %.3f s after the last position)" % delay)


def check_texts(peer, check):
    texts = [t for _, t in peer.texts]
    up = [t for t in texts if t.startswith("CAS: px4-cas up, ")]
    check("the daemon announces itself once (\"CAS: px4-cas up, ...\")", len(up) == 1, str(texts))
    bye = [t for t in texts if t.startswith("CAS: px4-cas stopped (SIGTERM")]
    check(
        "its last words, longer than one STATUSTEXT, arrive whole in chunks",
        len(bye) == 1 and len(bye[0]) > 50 and bye[0].endswith("until it is restarted"),
        str(texts),
    )
    if bye:
        print("     (%d characters: %r)" % (len(bye[0]), bye[0]))


def check_signing(peer, summary, check):
    ours = [m for s, c, m in peer.heartbeats if (s, c) == (1, 191)]
    check(
        "every daemon HEARTBEAT signed and verified by pymavlink",
        bool(ours) and all(m.get_signed() for m in ours),
        "%d heartbeats, %d signed" % (len(ours), sum(m.get_signed() for m in ours)),
    )
    link = (summary or {}).get("links", [{}])[0]
    drops = ["unsigned", "bad_signature", "replayed", "streams_full", "undecodable"]
    check(
        "every pymavlink frame accepted by the daemon's require link",
        link.get("signing") == "require"
        and link.get("received", 0) > 0
        and link.get("accepted") == link.get("received")
        and all(link.get(d) == 0 for d in drops),
        str(link),
    )
    if link:
        print("     (require link: %d frames received, %d accepted)" % (link["received"], link["accepted"]))


if __name__ == "__main__":
    main()
