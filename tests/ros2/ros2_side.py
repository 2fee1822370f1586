#!/usr/bin/env python3
"""The ROS 2 side of the sites' ROS 2 tests, written against an implementation
of the format that is not the project's: `rosbags` (the Jazzy message
definitions, their CDR serialisers and RIHS01 type hashes) over
`eclipse-zenoh`, with Pinocchio for the arms' kinematics.

    ros2_side.py listen --connect EP --seconds S --urdf SLAVE --urdf MASTER [--domain D] [--mode client]
    ros2_side.py router --listen EP [--seconds S]
    ros2_side.py twist --connect EP [--linear VX VY VZ] [--seconds S] [--mode client]
    ros2_side.py device --connect EP [--push M] [--rate HZ]

listens to every ROS 2 topic in the domain, decodes each sample with the
type its key names (refusing a key whose type hash is not rosbags' hash for
that type), reads rmw_zenoh's attachment (sequence, source time, gid), reads
the liveliness tokens, checks each arm's tool pose and /tf against
Pinocchio's forward kinematics at the joint state of the same sample, and
prints one JSON object.

`twist` publishes cmd_vel as teleop_twist_keyboard would; `device` plays a
Cartesian haptic device's ROS 2 driver (device/pose, device/twist,
device/enable out; device/wrench_command in) held by a firm hand that
follows a script: rest, push along +x, hold, let go of the dead-man, take it
again and pull back, rest, fall silent while the hand moves along +y, speak
again. It records every wrench it is sent and the slave's wrench and pose.
"""

import argparse
import json
import struct
import sys
import threading
import time
from collections import defaultdict

import numpy as np
import pinocchio as pin
import zenoh
import zenoh.ext
from rosbags.typesys import Stores, get_typestore

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def ros_type(dds):
    """`sensor_msgs::msg::dds_::JointState_` → `sensor_msgs/msg/JointState`."""
    pkg, kind, _, name = dds.split("::")
    return f"{pkg}/{kind}/{name[:-1]}"


def attachment(raw):
    """rmw_zenoh's attachment: i64 sequence, i64 source time (ns), 16-byte gid with its length."""
    if raw is None or len(raw) != 33 or raw[16] != 16:
        raise ValueError(f"attachment {raw!r}: expected 8 + 8 + 1 + 16 bytes")
    seq, stamp = struct.unpack_from("<qq", raw, 0)
    return seq, stamp, raw[17:].hex()


def leaf_link(model):
    parents = {model.frames[model.frames[i].parentFrame].name for i in range(model.nframes)}
    bodies = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
    return [b for b in bodies if b not in parents][-1]


class Arm:
    """One arm's model for checking what a site publishes about it."""

    def __init__(self, urdf):
        self.model = pin.buildModelFromUrdf(urdf)
        self.data = self.model.createData()
        self.tip = leaf_link(self.model)
        self.joint_names = [n for n in self.model.names[1:]]

    def frames(self, names, q):
        full = pin.neutral(self.model)
        for name, value in zip(names, q):
            j = self.model.getJointId(name)
            full[self.model.joints[j].idx_q] = value
        pin.framesForwardKinematics(self.model, self.data, full)
        return {f.name: self.data.oMf[i] for i, f in enumerate(self.model.frames)}


def pose_error(se3, p, quat_xyzw):
    """Position (m) and rotation (rad) error between a Pinocchio SE3 and a ROS pose."""
    x, y, z, w = quat_xyzw
    r = pin.Quaternion(w, x, y, z).normalized().toRotationMatrix()
    dp = float(np.linalg.norm(se3.translation - np.asarray(p)))
    dr = float(np.linalg.norm(pin.log3(se3.rotation.T @ r)))
    return dp, dr


def router(a):
    """A Zenoh router, as rmw_zenohd is one (its defaults: router mode, no
    multicast scouting), for the time given: the ROS 2 host's router."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("listen/endpoints", json.dumps(a.listen))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    print(json.dumps({"router": str(session.info.zid())}), flush=True)
    time.sleep(a.seconds)
    session.close()


def listen(a):
    conf = zenoh.Config()
    # A client reaches the sites only through what it connects to: with
    # --mode client and a router's endpoint, the router's routing is tested.
    conf.insert_json5("mode", json.dumps(a.mode))
    conf.insert_json5("connect/endpoints", json.dumps(a.connect))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    lock = threading.Lock()
    topics = defaultdict(lambda: {"count": 0, "bad_hash": 0, "undecodable": 0, "bad_attachment": 0,
                                  "sequences": [], "gids": set(), "type": None, "last": None})
    by_seq = defaultdict(dict)  # (arm, seq) -> {topic: msg}

    raw = []  # (key, payload, attachment) as they came: decoded after the window

    def on_sample(s):
        # Only copied here: decoding in the callback (rosbags, ~1 ms a sample)
        # fell behind both sites' 2 000 samples/s on a loaded machine.
        att = None if s.attachment is None else bytes(s.attachment.to_bytes())
        raw.append((str(s.key_expr), bytes(s.payload.to_bytes()), att))

    def decode(key, payload, att):
        parts = key.split("/")
        if len(parts) < 4 or parts[0] != str(a.domain):
            return
        topic = "/" + "/".join(parts[1:-2])
        dds, hash_ = parts[-2], parts[-1]
        t = topics[topic]
        t["count"] += 1
        try:
            typename = ros_type(dds)
            t["type"] = typename
            if TYPESTORE.hash_rihs01(typename) != hash_:
                t["bad_hash"] += 1
                return
            msg = TYPESTORE.deserialize_cdr(payload, typename)
        except Exception as e:  # noqa: BLE001 - counted and reported
            t["undecodable"] += 1
            t["error"] = str(e)
            return
        try:
            seq, _, gid = attachment(att)
        except ValueError as e:
            t["bad_attachment"] += 1
            t["error"] = str(e)
            return
        t["sequences"].append(seq)
        t["gids"].add(gid)
        t["last"] = msg
        arm = topic.strip("/").split("/")[0]
        if topic == "/tf":
            arm = msg.transforms[0].child_frame_id.split("/")[0] if msg.transforms else "?"
        elif arm == "operator":
            arm = "master"
        by_seq[(arm, seq)][topic] = msg

    seen, gone = set(), set()

    def on_token(s):
        with lock:
            (gone if s.kind == zenoh.SampleKind.DELETE else seen).add(str(s.key_expr))

    tokens_sub = session.liveliness().declare_subscriber(f"@ros2_lv/{a.domain}/**", on_token, history=True)
    sub = session.declare_subscriber(f"{a.domain}/**", on_sample)
    # The latched topics (/tf_static, robot_description) published before
    # this session joined: from the publishers' caches, as a transient-local
    # ROS 2 subscriber gets them (zenoh-ext's advanced subscriber).
    latched = defaultdict(list)  # topic -> [(payload, attachment)]

    def on_latched(s):
        att = None if s.attachment is None else bytes(s.attachment.to_bytes())
        with lock:
            latched[str(s.key_expr)].append((bytes(s.payload.to_bytes()), att))

    latched_subs = [zenoh.ext.declare_advanced_subscriber(
        session, key, on_latched,
        history=zenoh.ext.HistoryConfig(detect_late_publishers=True, max_samples=1))
        for key in (f"{a.domain}/tf_static/**", f"{a.domain}/*/robot_description/**")]
    time.sleep(a.seconds)
    sub.undeclare()
    tokens_sub.undeclare()
    for ls in latched_subs:
        ls.undeclare()
    tokens = sorted(seen)
    session.close()
    for key, payload, att in raw:
        decode(key, payload, att)

    # The fixed links, per arm: child -> (parent, translation, rotation xyzw).
    fixed = {"slave": {}, "master": {}}
    descriptions = {}
    for key, got in latched.items():
        parts = key.split("/")
        typename = ros_type(parts[-2])
        for payload, _ in got:
            msg = TYPESTORE.deserialize_cdr(payload, typename)
            if parts[1] == "tf_static":
                for ts in msg.transforms:
                    arm, child = ts.child_frame_id.split("/", 1)
                    tr, ro = ts.transform.translation, ts.transform.rotation
                    fixed.setdefault(arm, {})[child] = (ts.header.frame_id.split("/", 1)[1],
                                                        (tr.x, tr.y, tr.z), (ro.x, ro.y, ro.z, ro.w))
            else:
                descriptions[parts[1]] = msg.data
    arms = {"slave": Arm(a.urdf[0]), "master": Arm(a.urdf[1])}
    pose_topic = {"slave": "/slave/tool_pose", "master": "/master/handle_pose"}
    checks = {arm: {"samples": 0, "pose_err_m": 0.0, "pose_err_rad": 0.0, "tf_err_m": 0.0,
                    "tf_err_rad": 0.0, "tf_frames": 0, "names_match": True} for arm in arms}
    for (arm, _), msgs in by_seq.items():
        js = msgs.get(f"/{arm}/joint_states")
        pose = msgs.get(pose_topic.get(arm, ""))
        tf = msgs.get("/tf")
        if arm not in arms or js is None or pose is None or tf is None:
            continue
        m, c = arms[arm], checks[arm]
        c["samples"] += 1
        c["names_match"] &= list(js.name) == m.joint_names
        frames = m.frames(js.name, js.position)
        p, o = pose.pose.position, pose.pose.orientation
        dp, dr = pose_error(frames[m.tip], (p.x, p.y, p.z), (o.x, o.y, o.z, o.w))
        c["pose_err_m"], c["pose_err_rad"] = max(c["pose_err_m"], dp), max(c["pose_err_rad"], dr)
        # The tree, /tf's joints and /tf_static's fixed links, composed from
        # the base: each link's pose against Pinocchio's.
        edges = dict(fixed.get(arm, {}))
        for ts in tf.transforms:
            tr, ro = ts.transform.translation, ts.transform.rotation
            edges[ts.child_frame_id.split("/", 1)[1]] = (ts.header.frame_id.split("/", 1)[1],
                                                         (tr.x, tr.y, tr.z), (ro.x, ro.y, ro.z, ro.w))

        def in_base(name, depth=0):
            if name not in edges or depth > 64:
                return pin.SE3.Identity()
            parent, t, q = edges[name]
            x, y, z, w = q
            local = pin.SE3(pin.Quaternion(w, x, y, z).matrix(), np.array(t))
            return in_base(parent, depth + 1) * local

        for name in edges:
            x = in_base(name)
            q = pin.Quaternion(x.rotation)
            dp, dr = pose_error(frames[name], tuple(x.translation), (q.x, q.y, q.z, q.w))
            c["tf_err_m"], c["tf_err_rad"] = max(c["tf_err_m"], dp), max(c["tf_err_rad"], dr)
        c["tf_frames"] = max(c["tf_frames"], len(edges))
        c["tf_static_frames"] = len(fixed.get(arm, {}))
        c["description_has_links"] = all(f'name="{l}"' in descriptions.get(arm, "") for l in edges)

    # Each endpoint token's type hash must be rosbags' hash for the type it names.
    token_hash_errors = []
    for tok in tokens:
        parts = tok.split("/")
        if len(parts) >= 13 and parts[5] in ("MP", "MS"):
            if TYPESTORE.hash_rihs01(ros_type(parts[10])) != parts[11]:
                token_hash_errors.append(tok)
    out = {"tokens": tokens, "tokens_gone": sorted(gone), "token_hash_errors": token_hash_errors, "checks": checks, "topics": {}}
    for name, t in topics.items():
        seqs = t["sequences"]
        entry = {k: t[k] for k in ("count", "bad_hash", "undecodable", "bad_attachment", "type")}
        entry["error"] = t.get("error")
        entry["publishers"] = len(t["gids"])
        entry["sequence_increasing"] = all(b > a_ for a_, b in zip(seqs, seqs[1:])) if len(t["gids"]) == 1 else None
        last = t["last"]
        if last is not None and hasattr(last, "pose"):
            p = last.pose.position
            entry["last_position"] = [p.x, p.y, p.z]
            entry["frame_id"] = last.header.frame_id
        if last is not None and hasattr(last, "wrench"):
            f = last.wrench.force
            entry["last_force"] = [f.x, f.y, f.z]
        if last is not None and hasattr(last, "position") and hasattr(last, "name"):
            entry["names"] = list(last.name)
            entry["last_q"] = [float(v) for v in last.position]
            entry["stamp"] = last.header.stamp.sec + last.header.stamp.nanosec * 1e-9
        out["topics"][name] = entry
    forces = [float(np.linalg.norm([m.wrench.force.x, m.wrench.force.y, m.wrench.force.z]))
              for (arm, _), msgs in by_seq.items() for topic, m in msgs.items() if hasattr(m, "wrench")
              and topic == "/operator/felt_wrench"]
    out["felt_force_max_n"] = max(forces, default=0.0)
    forces = [float(np.linalg.norm([m.wrench.force.x, m.wrench.force.y, m.wrench.force.z]))
              for (arm, _), msgs in by_seq.items() for topic, m in msgs.items() if topic == "/slave/wrench"]
    out["contact_force_max_n"] = max(forces, default=0.0)
    json.dump(out, sys.stdout, indent=1)
    print()


def twist(a):
    """Publishes geometry_msgs/msg/Twist on cmd_vel as teleop_twist_keyboard would
    (rosbags' serialiser, rmw_zenoh's key, attachment and token), and reports
    the slave's tool positions before, and after, from /slave/tool_pose."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(a.mode))
    conf.insert_json5("connect/endpoints", json.dumps(a.connect))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    name = "geometry_msgs/msg/Twist"
    h = TYPESTORE.hash_rihs01(name)
    key = f"{a.domain}/cmd_vel/geometry_msgs::msg::dds_::Twist_/{h}"
    zid = str(session.zid())
    token = session.liveliness().declare_token(
        f"@ros2_lv/{a.domain}/{zid}/0/10/MP/%/%/teleop_twist_keyboard/%cmd_vel/geometry_msgs::msg::dds_::Twist_/{h}/::,10:,:,:,,")
    node = session.liveliness().declare_token(f"@ros2_lv/{a.domain}/{zid}/0/0/NN/%/%/teleop_twist_keyboard")
    pub = session.declare_publisher(key)
    Twist, Vector3 = TYPESTORE.types[name], TYPESTORE.types["geometry_msgs/msg/Vector3"]
    lock = threading.Lock()
    poses = {"slave": [], "master": []}

    def on_pose(s):
        parts = str(s.key_expr).split("/")
        msg = TYPESTORE.deserialize_cdr(bytes(s.payload.to_bytes()), ros_type(parts[-2]))
        p = msg.pose.position
        with lock:
            poses[parts[1]].append([p.x, p.y, p.z])

    subs = [session.declare_subscriber(f"{a.domain}/{t}/**", on_pose) for t in ("slave/tool_pose", "master/handle_pose")]
    time.sleep(a.settle)
    with lock:
        before = {k: (v[-1] if v else None) for k, v in poses.items()}
    seq, t_end = 0, time.time() + a.seconds
    while time.time() < t_end:
        seq += 1
        msg = Twist(linear=Vector3(x=a.linear[0], y=a.linear[1], z=a.linear[2]),
                    angular=Vector3(x=0.0, y=0.0, z=0.0))
        att = struct.pack("<qq", seq, time.time_ns()) + bytes([16]) + bytes(16)
        pub.put(bytes(TYPESTORE.serialize_cdr(msg, name)), attachment=att)
        time.sleep(0.05)
    # A zero Twist at the end, as teleop_twist_keyboard sends when it stops.
    zero = Twist(linear=Vector3(x=0.0, y=0.0, z=0.0), angular=Vector3(x=0.0, y=0.0, z=0.0))
    att = struct.pack("<qq", seq + 1, time.time_ns()) + bytes([16]) + bytes(16)
    pub.put(bytes(TYPESTORE.serialize_cdr(zero, name)), attachment=att)
    time.sleep(a.settle)
    tokens = [str(r.ok.key_expr) for r in session.liveliness().get(f"@ros2_lv/{a.domain}/**", timeout=2.0) if r.ok]
    with lock:
        after = {k: (v[-1] if v else None) for k, v in poses.items()}
    for sub in subs:
        sub.undeclare()
    del token, node
    session.close()
    json.dump({"before": before, "after": after, "published": seq, "tokens": tokens}, sys.stdout)
    print()


def session_of(a):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps(a.connect))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def device(a):
    """A haptic device's driver: publishes the handle's pose and twist at
    `--rate` and the dead-man, records the wrench commands it is sent."""
    session = session_of(a)
    zid = str(session.zid())
    ns = "device"
    types = {
        "pose": "geometry_msgs/msg/PoseStamped",
        "twist": "geometry_msgs/msg/TwistStamped",
        "enable": "std_msgs/msg/Bool",
        "wrench_command": "geometry_msgs/msg/WrenchStamped",
    }

    def dds(name):
        pkg, kind, t = name.split("/")
        return f"{pkg}::{kind}::dds_::{t}_"

    def key(topic):
        name = types[topic]
        return f"{a.domain}/{ns}/{topic}/{dds(name)}/{TYPESTORE.hash_rihs01(name)}"

    node = session.liveliness().declare_token(f"@ros2_lv/{a.domain}/{zid}/0/0/NN/%/%/haptic_driver")
    tokens_own = [session.liveliness().declare_token(
        f"@ros2_lv/{a.domain}/{zid}/0/{i + 1}/MP/%/%/haptic_driver/%{ns}%{t}/{dds(types[t])}/{TYPESTORE.hash_rihs01(types[t])}/::,10:,:,:,,")
        for i, t in enumerate(("pose", "twist", "enable"))]
    pubs = {t: session.declare_publisher(key(t)) for t in ("pose", "twist", "enable")}
    T = TYPESTORE.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    Vector3, Point, Quat = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"]
    Pose, Twist = T["geometry_msgs/msg/Pose"], T["geometry_msgs/msg/Twist"]
    seq = {"n": 0}
    t0, t0_wall = time.monotonic(), time.time_ns()

    def put(topic, msg):
        seq["n"] += 1
        att = struct.pack("<qq", seq["n"], time.time_ns()) + bytes([16]) + bytes(16)
        pubs[topic].put(bytes(TYPESTORE.serialize_cdr(msg, types[topic])), attachment=att)

    def header():
        ns_now = time.time_ns()
        return Header(stamp=Time(sec=ns_now // 10**9, nanosec=ns_now % 10**9), frame_id="device_base")

    lock = threading.Lock()
    wrenches, slave_wrench, slave_pose = [], [], []

    def on_wrench(s):
        msg = TYPESTORE.deserialize_cdr(bytes(s.payload.to_bytes()), types["wrench_command"])
        f, m = msg.wrench.force, msg.wrench.torque
        with lock:
            # Received (s from the start), the wrench, its frame, and when the
            # operator's tick made it (its stamp, s from the start).
            sent = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9 - t0_wall * 1e-9
            wrenches.append([time.monotonic() - t0, f.x, f.y, f.z, m.x, m.y, m.z, msg.header.frame_id, sent])

    def on_slave(s):
        parts = str(s.key_expr).split("/")
        msg = TYPESTORE.deserialize_cdr(bytes(s.payload.to_bytes()), ros_type(parts[-2]))
        now = time.monotonic() - t0
        with lock:
            if parts[2] == "wrench":
                f = msg.wrench.force
                slave_wrench.append([now, f.x, f.y, f.z])
            else:
                p = msg.pose.position
                slave_pose.append([now, p.x, p.y, p.z])

    subs = [session.declare_subscriber(key("wrench_command"), on_wrench),
            session.declare_subscriber(f"{a.domain}/slave/wrench/**", on_slave),
            session.declare_subscriber(f"{a.domain}/slave/tool_pose/**", on_slave)]
    # The script (s from the start): the hand's position and velocity along x and y (m, m/s).
    rest, push, hold, released, back, rest2, silent, again = 1.5, 1.0, 1.5, 0.6, 0.6, 0.8, 0.6, 1.2
    marks = {}
    t = 0.0
    for name, length in (("rest", rest), ("push", push), ("hold", hold), ("released", released),
                         ("back", back), ("rest2", rest2), ("silent", silent), ("again", again)):
        marks[name] = [t, t + length]
        t += length
    end = t

    def hand(t):
        x = vx = y = 0.0
        (p0, p1), (h1, _), (b0, b1) = marks["push"], marks["released"], marks["back"]
        if p0 <= t < p1:
            x, vx = a.push * (t - p0) / push, a.push / push
        elif p1 <= t < b0:
            x = a.push
        elif b0 <= t < b1:
            x, vx = a.push * (1 - (t - b0) / back), -a.push / back
        s0, s1 = marks["silent"]
        if s0 <= t < s1:
            y, vy = a.shift * (t - s0) / silent, a.shift / silent
        elif t >= s1:
            y, vy = a.shift, 0.0
        else:
            vy = 0.0
        return (x, y), (vx, vy)

    # rosbags builds each type's serializer on its first use (132 ms for a PoseStamped):
    # built here, a sample stamped in the loop is not sent that much later
    # than its stamp (the operator's filter would take the first slow one as
    # the stream's pace and refuse the prompt ones after it for 0.5 s).
    for topic, msg in (("pose", T["geometry_msgs/msg/PoseStamped"](header=header(), pose=Pose(
            position=Point(x=0.0, y=0.0, z=0.0), orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0)))),
                       ("twist", T["geometry_msgs/msg/TwistStamped"](header=header(), twist=Twist(
                           linear=Vector3(x=0.0, y=0.0, z=0.0), angular=Vector3(x=0.0, y=0.0, z=0.0)))),
                       ("enable", T["std_msgs/msg/Bool"](data=False))):
        TYPESTORE.serialize_cdr(msg, types[topic])
    period, n, last_enable = 1.0 / a.rate, 0, -1.0
    published = {"pose": 0, "enable": []}
    while True:
        t = time.monotonic() - t0
        if t >= end:
            break
        (x, y), (vx, vy) = hand(t)
        enabled = not (marks["released"][0] <= t < marks["released"][1])
        if t - last_enable >= 0.05 or enabled != published.get("enabled"):
            put("enable", T["std_msgs/msg/Bool"](data=enabled))
            if enabled != published.get("enabled"):
                published["enable"].append([t, enabled])
            published["enabled"], last_enable = enabled, t
        if not (marks["silent"][0] <= t < marks["silent"][1]):
            h = header()
            put("pose", T["geometry_msgs/msg/PoseStamped"](header=h, pose=Pose(
                position=Point(x=x, y=y, z=0.0), orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0))))
            put("twist", T["geometry_msgs/msg/TwistStamped"](header=h, twist=Twist(
                linear=Vector3(x=vx, y=vy, z=0.0), angular=Vector3(x=0.0, y=0.0, z=0.0))))
            published["pose"] += 1
        n += 1
        time.sleep(max(0.0, t0 + n * period - time.monotonic()))
    tokens = [str(r.ok.key_expr) for r in session.liveliness().get(f"@ros2_lv/{a.domain}/**", timeout=2.0) if r.ok]
    for sub in subs:
        sub.undeclare()
    del tokens_own, node
    session.close()
    with lock:
        out = {"marks": marks, "t0_wall_ns": t0_wall, "wrenches": wrenches, "slave_wrench": slave_wrench,
               "slave_pose": slave_pose,
               "poses_published": published["pose"], "enable": published["enable"], "tokens": tokens,
               "hashes": {t: TYPESTORE.hash_rihs01(n) for t, n in types.items()}}
    json.dump(out, sys.stdout)
    print()


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    li = sub.add_parser("listen", help="decode every topic and check it")
    li.add_argument("--connect", action="append", required=True, help="Zenoh endpoint of a site (repeatable)")
    li.add_argument("--domain", type=int, default=0)
    li.add_argument("--seconds", type=float, default=3.0)
    li.add_argument("--urdf", action="append", required=True, help="the slave's, then the master's URDF")
    li.add_argument("--mode", choices=["peer", "client"], default="peer")
    ro = sub.add_parser("router", help="run a Zenoh router (rmw_zenohd's role)")
    ro.add_argument("--listen", action="append", required=True)
    ro.add_argument("--seconds", type=float, default=20.0)
    tw = sub.add_parser("twist", help="publish Twist on cmd_vel, report the slave's move")
    tw.add_argument("--connect", action="append", required=True)
    tw.add_argument("--domain", type=int, default=0)
    tw.add_argument("--seconds", type=float, default=2.5, help="how long to publish")
    tw.add_argument("--settle", type=float, default=1.5, help="wait before and after (s)")
    tw.add_argument("--linear", type=float, nargs=3, default=[0.1, 0.0, 0.0], help="m/s")
    tw.add_argument("--mode", choices=["peer", "client"], default="peer")
    de = sub.add_parser("device", help="play a haptic device's ROS 2 driver, record its wrench commands")
    de.add_argument("--connect", action="append", required=True)
    de.add_argument("--domain", type=int, default=0)
    de.add_argument("--rate", type=float, default=500.0, help="pose and twist rate (Hz)")
    de.add_argument("--push", type=float, default=0.005, help="how far the hand pushes along +x (m, device frame)")
    de.add_argument("--shift", type=float, default=0.01, help="how far it moves along +y while silent (m)")
    a = p.parse_args()
    if a.command == "listen":
        listen(a)
    elif a.command == "router":
        router(a)
    elif a.command == "twist":
        twist(a)
    elif a.command == "device":
        device(a)


if __name__ == "__main__":
    main()
