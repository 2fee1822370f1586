//! A ROS 2 peer built on hiroz, for checking the sites' ROS 2 interface
//! with an implementation of rmw_zenoh that is not this project's: hiroz's
//! graph (from the liveliness tokens, which it refuses when they are not
//! rmw_zenoh's), its CDR and its generated message types.
//!
//! ```text
//! teleop-hiroz-peer listen --connect tcp/127.0.0.1:7447 --node teleop_remote --node teleop_operator
//! teleop-hiroz-peer device --connect tcp/127.0.0.1:7447 --enable-first 1.0
//! ```
//!
//! Each prints one JSON document on stdout when done (progress on stderr).

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{bail, Result};
use clap::{Args, Parser, Subcommand};
use hiroz::context::{ZContext, ZContextBuilder};
use hiroz::entity::{EndpointKind, Entity};
use hiroz::qos::{QosDurability, QosHistory, QosProfile, QosReliability};
use hiroz::Builder;
use hiroz_msgs::builtin_interfaces::Time;
use hiroz_msgs::geometry_msgs::{
    Point, Pose, PoseStamped, Quaternion, Twist, TwistStamped, Vector3, WrenchStamped,
};
use hiroz_msgs::sensor_msgs::JointState;
use hiroz_msgs::std_msgs::{Bool, Header, String as RosString};
use hiroz_msgs::tf2_msgs::TFMessage;
use serde_json::{json, Value};

#[derive(Parser)]
#[command(about = "A hiroz ROS 2 peer for the teleoperation sites' topics")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Waits for the named nodes, lists the graph (nodes, topics, types,
    /// QoS), subscribes to every topic those nodes publish and decodes it.
    Listen(Listen),
    /// Plays a Cartesian haptic device's driver: pose and twist streams, a
    /// latched (TRANSIENT_LOCAL) dead-man, and the wrench commands read.
    Device(Device),
}

#[derive(Args)]
struct Session {
    /// A Zenoh endpoint (the host's router); repeatable.
    #[arg(long, required_unless_present = "listen")]
    connect: Vec<String>,
    /// An endpoint to listen on (with `--mode peer`), for a site that
    /// connects to this peer; repeatable.
    #[arg(long)]
    listen: Vec<String>,
    /// Zenoh mode: a ROS 2 process is a client of its host's router.
    #[arg(long, default_value = "client")]
    mode: String,
    /// ROS_DOMAIN_ID.
    #[arg(long, default_value_t = 0)]
    domain: usize,
    /// Mutual TLS: the CA, this peer's certificate and its key (PEM files).
    #[arg(long, num_args = 3, value_names = ["CA", "CERT", "KEY"])]
    tls: Option<Vec<String>>,
}

#[derive(Args)]
struct Listen {
    #[command(flatten)]
    session: Session,
    /// A node that must be in the graph (repeatable).
    #[arg(long = "node")]
    nodes: Vec<String>,
    /// How long to wait for the nodes and their topics (s).
    #[arg(long, default_value_t = 10.0)]
    discover: f64,
    /// How long to receive once subscribed (s).
    #[arg(long, default_value_t = 3.0)]
    seconds: f64,
}

#[derive(Args)]
struct Device {
    #[command(flatten)]
    session: Session,
    /// The device's topics' prefix (`[device] topics`).
    #[arg(long, default_value = "device")]
    topics: String,
    /// The enable is published (true, TRANSIENT_LOCAL, once) this long
    /// before the pose and twist streams start (s).
    #[arg(long, default_value_t = 1.0)]
    enable_first: f64,
    /// How long the pose and twist stream (s).
    #[arg(long, default_value_t = 4.0)]
    seconds: f64,
    /// Pose and twist rate (Hz).
    #[arg(long, default_value_t = 200.0)]
    rate: f64,
    /// The handle moves along +x this far over the run, at constant speed (m).
    #[arg(long, default_value_t = 0.01)]
    travel: f64,
    /// A PoseStamped topic to record while streaming (the slave's tool pose):
    /// its first and last positions are reported.
    #[arg(long)]
    watch: Option<String>,
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let out = match cli.command {
        Command::Listen(a) => listen(&a)?,
        Command::Device(a) => device(&a)?,
    };
    println!("{out}");
    Ok(())
}

fn context(s: &Session) -> Result<ZContext> {
    let mut b = ZContextBuilder::default()
        .with_domain_id(s.domain)
        .with_mode(s.mode.clone())
        .with_connect_endpoints(s.connect.clone())
        .with_listen_endpoints(s.listen.clone())
        .disable_multicast_scouting();
    if let Some([ca, cert, key]) = s.tls.as_deref() {
        b = b
            .with_json("transport/link/tls/root_ca_certificate", ca)
            .with_json("transport/link/tls/enable_mtls", true)
            .with_json("transport/link/tls/connect_certificate", cert)
            .with_json("transport/link/tls/connect_private_key", key)
            .with_json("transport/link/tls/listen_certificate", cert)
            .with_json("transport/link/tls/listen_private_key", key);
    }
    b.build()
        .map_err(|e| anyhow::anyhow!("hiroz context on {:?}: {e}", s.connect))
}

fn qos_json(q: &hiroz_protocol::qos::QosProfile) -> Value {
    json!(format!("{q:?}"))
}

/// hiroz's errors (zenoh's boxed error) as this program's.
fn hz(e: Box<dyn std::error::Error + Send + Sync>) -> anyhow::Error {
    anyhow::anyhow!("hiroz: {e}")
}

/// A topic as the graph has it: its type and its endpoints' nodes and QoS.
fn endpoints(ctx: &ZContext, topic: &str, kind: EndpointKind) -> Vec<Value> {
    ctx.graph()
        .get_entities_by_topic(kind, topic)
        .iter()
        .filter_map(|e| match &**e {
            Entity::Endpoint(ep) => Some(json!({
                "node": ep.node.as_ref().map(|n| n.name.clone()),
                "namespace": ep.node.as_ref().map(|n| n.namespace.clone()),
                "type": ep.type_info.as_ref().map(|t| ros_name(&t.name)),
                "hash": ep.type_info.as_ref().map(|t| format!("{:?}", t.hash)),
                "qos": qos_json(&ep.qos),
                "transient_local": matches!(ep.qos.durability, hiroz_protocol::qos::QosDurability::TransientLocal),
            })),
            Entity::Node(_) => None,
        })
        .collect()
}

/// `pkg::msg::dds_::Name_` (the graph's form) as `pkg/msg/Name`.
fn ros_name(dds: &str) -> String {
    match dds.split("::").collect::<Vec<_>>()[..] {
        [pkg, kind, "dds_", name] => format!("{pkg}/{kind}/{}", name.trim_end_matches('_')),
        _ => dds.to_string(),
    }
}

fn listen(a: &Listen) -> Result<Value> {
    let ctx = context(&a.session)?;
    let start = Instant::now();
    // Discovery: until every named node is there and the topic set has
    // not changed for a second.
    let (mut topics, mut stable_since) = (Vec::new(), Instant::now());
    loop {
        let nodes: Vec<String> = ctx
            .graph()
            .get_node_names()
            .into_iter()
            .map(|(n, _)| n)
            .collect();
        let mut now = ctx.graph().get_topic_names_and_types();
        now.sort();
        if now != topics {
            topics = now;
            stable_since = Instant::now();
        }
        let all = a.nodes.iter().all(|n| nodes.contains(n));
        if all && stable_since.elapsed() > Duration::from_secs(1) {
            break;
        }
        if start.elapsed().as_secs_f64() > a.discover {
            eprintln!(
                "hiroz peer: discovery ended after {} s; nodes {nodes:?}",
                a.discover
            );
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let nodes: Vec<Value> = ctx
        .graph()
        .get_node_names()
        .into_iter()
        .map(|(name, namespace)| json!({"name": name, "namespace": namespace}))
        .collect();
    let mut graph = Vec::new();
    let node = ctx.create_node("hiroz_listener").build().map_err(hz)?;
    let decoded: Arc<Mutex<BTreeMap<String, Value>>> = Default::default();
    let mut subscribers: Vec<Box<dyn FnOnce() + Send>> = Vec::new();
    for (topic, dds) in &topics {
        let type_name = &ros_name(dds);
        let publishers = endpoints(&ctx, topic, EndpointKind::Publisher);
        let subscriptions = endpoints(&ctx, topic, EndpointKind::Subscription);
        let ours = |list: &[Value]| {
            list.iter().any(|e| {
                a.nodes
                    .iter()
                    .any(|n| e["node"].as_str() == Some(n.as_str()))
            })
        };
        let published = ours(&publishers);
        let latched = publishers
            .iter()
            .any(|e| e["transient_local"].as_bool() == Some(true));
        graph.push(json!({
            "name": topic, "type": type_name,
            "publishers": publishers, "subscribers": subscriptions,
        }));
        if !published {
            continue;
        }
        eprintln!(
            "hiroz peer: subscribing to {topic} ({type_name}{})",
            if latched { ", transient local" } else { "" }
        );
        let qos = QosProfile {
            reliability: QosReliability::Reliable,
            durability: if latched {
                QosDurability::TransientLocal
            } else {
                QosDurability::Volatile
            },
            history: QosHistory::from_depth(10),
            ..Default::default()
        };
        let until = start + Duration::from_secs_f64(a.discover + a.seconds);
        let out = decoded.clone();
        let t = topic.clone();
        let run = receive(&node, &t, type_name, qos, until, out)?;
        subscribers.push(run);
    }
    let threads: Vec<_> = subscribers.into_iter().map(std::thread::spawn).collect();
    for t in threads {
        let _ = t.join();
    }
    let decoded = decoded.lock().unwrap().clone();
    Ok(json!({"nodes": nodes, "topics": graph, "decoded": decoded}))
}

/// What a typed message says, for the test to check.
trait Summary {
    fn summary(&self) -> Value;
}

fn stamp(t: &Time) -> f64 {
    t.sec as f64 + t.nanosec as f64 * 1e-9
}

impl Summary for JointState {
    fn summary(&self) -> Value {
        json!({"stamp": stamp(&self.header.stamp), "name": self.name, "position": self.position,
               "velocity": self.velocity, "effort": self.effort})
    }
}

impl Summary for PoseStamped {
    fn summary(&self) -> Value {
        let (p, q) = (&self.pose.position, &self.pose.orientation);
        json!({"stamp": stamp(&self.header.stamp), "frame_id": self.header.frame_id,
               "position": [p.x, p.y, p.z], "orientation": [q.x, q.y, q.z, q.w]})
    }
}

impl Summary for WrenchStamped {
    fn summary(&self) -> Value {
        let (f, m) = (&self.wrench.force, &self.wrench.torque);
        json!({"stamp": stamp(&self.header.stamp), "frame_id": self.header.frame_id,
               "force": [f.x, f.y, f.z], "torque": [m.x, m.y, m.z]})
    }
}

impl Summary for TFMessage {
    fn summary(&self) -> Value {
        let edges: Vec<Value> = self
            .transforms
            .iter()
            .map(|t| {
                let (p, q) = (&t.transform.translation, &t.transform.rotation);
                json!({"parent": t.header.frame_id, "child": t.child_frame_id,
                       "translation": [p.x, p.y, p.z], "rotation": [q.x, q.y, q.z, q.w]})
            })
            .collect();
        json!({"transforms": edges})
    }
}

impl Summary for RosString {
    fn summary(&self) -> Value {
        json!({"len": self.data.len(), "data": self.data})
    }
}

/// A subscriber on `topic` as `type_name`, and the loop that takes its
/// messages until `until` (run on a thread of its own).
fn receive(
    node: &hiroz::node::ZNode,
    topic: &str,
    type_name: &str,
    qos: QosProfile,
    until: Instant,
    out: Arc<Mutex<BTreeMap<String, Value>>>,
) -> Result<Box<dyn FnOnce() + Send>> {
    macro_rules! typed {
        ($t:ty) => {{
            let sub = node.create_sub::<$t>(topic).with_qos(qos).build().map_err(hz)?;
            let topic = topic.to_string();
            Box::new(move || {
                let (mut n, mut first, mut last) = (0u64, Value::Null, Value::Null);
                while Instant::now() < until {
                    let left = until.saturating_duration_since(Instant::now());
                    match sub.recv_timeout(left.min(Duration::from_millis(200))) {
                        Ok(m) => {
                            n += 1;
                            last = m.summary();
                            if n == 1 {
                                first = last.clone();
                            }
                        }
                        Err(_) => continue,
                    }
                }
                out.lock().unwrap().insert(topic, json!({"count": n, "first": first, "last": last}));
            }) as Box<dyn FnOnce() + Send>
        }};
    }
    Ok(match type_name {
        "sensor_msgs/msg/JointState" => typed!(JointState),
        "geometry_msgs/msg/PoseStamped" => typed!(PoseStamped),
        "geometry_msgs/msg/WrenchStamped" => typed!(WrenchStamped),
        "tf2_msgs/msg/TFMessage" => typed!(TFMessage),
        "std_msgs/msg/String" => typed!(RosString),
        other => bail!("topic {topic}: type {other} is not one this peer decodes"),
    })
}

fn now_time() -> Time {
    let d = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or_default();
    Time {
        sec: d.as_secs() as i32,
        nanosec: d.subsec_nanos(),
    }
}

fn device(a: &Device) -> Result<Value> {
    let ctx = context(&a.session)?;
    let node = ctx.create_node("haptic_driver").build().map_err(hz)?;
    let name = |t: &str| format!("{}/{t}", a.topics);
    let stream = QosProfile {
        reliability: QosReliability::BestEffort,
        history: QosHistory::from_depth(1),
        ..Default::default()
    };
    let latched = QosProfile {
        reliability: QosReliability::Reliable,
        durability: QosDurability::TransientLocal,
        history: QosHistory::from_depth(1),
        ..Default::default()
    };
    let enable = node
        .create_pub::<Bool>(&name("enable"))
        .with_qos(latched)
        .build()
        .map_err(hz)?;
    let pose = node
        .create_pub::<PoseStamped>(&name("pose"))
        .with_qos(stream)
        .build()
        .map_err(hz)?;
    let twist = node
        .create_pub::<TwistStamped>(&name("twist"))
        .with_qos(stream)
        .build()
        .map_err(hz)?;
    let wrenches = node
        .create_sub::<WrenchStamped>(&name("wrench_command"))
        .build()
        .map_err(hz)?;
    let watched = match &a.watch {
        Some(t) => Some(node.create_sub::<PoseStamped>(t).build().map_err(hz)?),
        None => None,
    };
    let (mut first_watched, mut last_watched) = (None, None);
    let t0 = Instant::now();
    enable.publish(&Bool { data: true }).map_err(hz)?;
    eprintln!(
        "hiroz peer: enable published (transient local), streams in {} s",
        a.enable_first
    );
    std::thread::sleep(Duration::from_secs_f64(a.enable_first));
    let (period, speed) = (1.0 / a.rate, a.travel / a.seconds);
    let start = Instant::now();
    let (mut n, mut received, mut max_force, mut first_wrench) = (0u64, 0u64, 0.0f64, None);
    let mut frames = std::collections::BTreeSet::new();
    while start.elapsed().as_secs_f64() < a.seconds {
        let t = start.elapsed().as_secs_f64();
        let header = Header {
            stamp: now_time(),
            frame_id: "device_base".into(),
        };
        pose.publish(&PoseStamped {
            header: header.clone(),
            pose: Pose {
                position: Point {
                    x: speed * t,
                    y: 0.0,
                    z: 0.0,
                },
                orientation: Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                    w: 1.0,
                },
            },
        })
        .map_err(hz)?;
        twist
            .publish(&TwistStamped {
                header,
                twist: Twist {
                    linear: Vector3 {
                        x: speed,
                        y: 0.0,
                        z: 0.0,
                    },
                    angular: Vector3 {
                        x: 0.0,
                        y: 0.0,
                        z: 0.0,
                    },
                },
            })
            .map_err(hz)?;
        n += 1;
        while let Ok(w) = wrenches.recv_timeout(Duration::ZERO) {
            received += 1;
            let f = &w.wrench.force;
            max_force = max_force.max((f.x * f.x + f.y * f.y + f.z * f.z).sqrt());
            frames.insert(w.header.frame_id.clone());
            first_wrench.get_or_insert(t0.elapsed().as_secs_f64());
        }
        while let Some(Ok(p)) = watched.as_ref().map(|w| w.recv_timeout(Duration::ZERO)) {
            let p = &p.pose.position;
            first_watched.get_or_insert([p.x, p.y, p.z]);
            last_watched = Some([p.x, p.y, p.z]);
        }
        let next = start + Duration::from_secs_f64(n as f64 * period);
        std::thread::sleep(next.saturating_duration_since(Instant::now()));
    }
    Ok(json!({
        "poses_published": n,
        "enable_published_s_before_streams": a.enable_first,
        "wrenches_received": received,
        "first_wrench_s": first_wrench,
        "max_force": max_force,
        "wrench_frames": frames,
        "watched_first": first_watched,
        "watched_last": last_watched,
    }))
}
