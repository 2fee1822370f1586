//! Rerun logging of a site's arm and numbers, off the control thread
//! (feature `viz`).
//!
//! - The control loop asks [`Viz::wants`] each tick (a comparison) and only
//!   then fills a fixed-size [`Sample`] and hands it to a bounded queue with
//!   `try_send` ([`Viz::offer`]): at the faster of the two logging rates, not
//!   every tick; no allocation, no waiting; a full queue drops the sample
//!   (counted). The queue is short on purpose (16 samples, 80 ms at
//!   200 Hz; the logger drains it every 4 ms), so that its slots are
//!   rewritten often (why: docs/DECISIONS.md, "The viewer's queue").
//! - A logging thread owns the Rerun stream: it poses the arm from our own
//!   forward kinematics at `pose_rate_hz` (default 60) and logs the plots at
//!   `plot_rate_hz` (default 200, sent in columns every 0.1 s), on two timelines: `sim_time` (the
//!   site's clock) and `wall_time`.
//! - Entity paths mirror site and kinematic tree:
//!   `<site>/<arm>/<base link>/<link 1>/…/<link n>` carry the joint
//!   transforms (parent from child, temporal), each link's visuals sit
//!   below with static transforms; `<site>/plots/<group>/<name>` the scalars,
//!   `<site>/arrows/<name>` the wrenches, `<site>/target` the target axes.
//! - Both sites log into one recording when they use the same recording id:
//!   one viewer shows one scene.

use std::path::PathBuf;
use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::Arc;

use crate::handover::Handover;

mod blueprint;

use nalgebra::{DVector, IsometryMatrix3, UnitQuaternion, Vector3};
use rerun::{RecordingStream, RecordingStreamBuilder};

use teleop_core::kinematics::forward_kinematics;
use teleop_core::kinetic_energy::kinetic_energy;
use teleop_core::model::Geometry;
use teleop_core::{Data, Model};

/// Most joints an arm drawn here may have.
pub const MAX_DOF: usize = 12;
/// Most plotted scalars per site.
pub const MAX_SCALARS: usize = 24;
/// Most arrows per site.
pub const MAX_ARROWS: usize = 4;
/// The arrows' colours, by slot: orange, cyan, magenta, yellow.
const ARROW_COLORS: [[u8; 3]; 4] = [
    [240, 140, 30],
    [30, 190, 230],
    [220, 60, 200],
    [230, 220, 40],
];
/// Most moving scene bodies per site (a pushed box).
pub const MAX_BODIES: usize = 8;

/// Where the recording goes (`--rerun`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Sink {
    Off,
    /// A viewer's gRPC endpoint; None: the local viewer.
    Connect(Option<String>),
    /// Start a viewer (needs `rerun` on PATH).
    Spawn,
    /// An .rrd file.
    Save(PathBuf),
}

impl std::str::FromStr for Sink {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "off" => Ok(Self::Off),
            "spawn" => Ok(Self::Spawn),
            "connect" => Ok(Self::Connect(None)),
            _ => {
                if let Some(url) = s.strip_prefix("connect=") {
                    Ok(Self::Connect(Some(url.to_string())))
                } else if let Some(file) = s.strip_prefix("save=") {
                    if file.is_empty() {
                        Err("--rerun save=FILE.rrd: the file name is missing".into())
                    } else {
                        Ok(Self::Save(PathBuf::from(file)))
                    }
                } else {
                    Err(format!(
                        "--rerun `{s}`: one of off, spawn, connect, connect=URL (e.g. rerun+http://127.0.0.1:9876/proxy), save=FILE.rrd"
                    ))
                }
            }
        }
    }
}

impl std::fmt::Display for Sink {
    /// The `--rerun` value that parses back to this sink.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Off => write!(f, "off"),
            Self::Spawn => write!(f, "spawn"),
            Self::Connect(None) => write!(f, "connect"),
            Self::Connect(Some(url)) => write!(f, "connect={url}"),
            Self::Save(p) => write!(f, "save={}", p.display()),
        }
    }
}

/// What to log and how often.
#[derive(Clone, Debug)]
pub struct VizSettings {
    pub sink: Sink,
    /// Shared by both sites so they land in one recording.
    pub recording_id: String,
    pub pose_rate_hz: f64,
    pub plot_rate_hz: f64,
    /// Queue length between the control thread and the logger (samples;
    /// keep it short, see the module docs).
    pub queue: usize,
}

impl Default for VizSettings {
    fn default() -> Self {
        Self {
            sink: Sink::Off,
            recording_id: "teleop".into(),
            pose_rate_hz: 60.0,
            plot_rate_hz: 200.0,
            queue: 16,
        }
    }
}

/// An arrow in the world frame (origin, vector), drawn when `shown`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Arrow {
    pub origin: [f64; 3],
    pub vector: [f64; 3],
    pub shown: bool,
}

/// One tick's worth of what a site shows (fixed size: crosses the queue without allocating).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    pub sim_time: f64,
    pub q: [f64; MAX_DOF],
    /// Joint velocities (for [`SiteScene::kinetic_energy`]).
    pub qd: [f64; MAX_DOF],
    /// World from the arm's base (position, quaternion w x y z), scaled by
    /// [`SiteScene::base_scale`]; None: identity. The master's moves when
    /// the clutch re-indexes the map.
    pub base: Option<[f64; 7]>,
    /// Target pose in the world frame (position, quaternion w x y z), if any.
    pub target: Option<[f64; 7]>,
    /// The elbow's target (world frame) when elbow tracking is on.
    pub elbow_target: Option<[f64; 3]>,
    pub arrows: [Arrow; MAX_ARROWS],
    pub scalars: [f64; MAX_SCALARS],
    /// The moving scene bodies' poses (world frame, position and
    /// quaternion w x y z), by [`SceneBox::moves`] slot.
    pub bodies: [[f64; 7]; MAX_BODIES],
}

impl Default for Sample {
    fn default() -> Self {
        Self {
            sim_time: 0.0,
            q: [0.0; MAX_DOF],
            qd: [0.0; MAX_DOF],
            base: None,
            target: None,
            elbow_target: None,
            arrows: [Arrow::default(); MAX_ARROWS],
            scalars: [f64::NAN; MAX_SCALARS],
            bodies: [[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]; MAX_BODIES],
        }
    }
}

/// Packs a pose for [`Sample::target`].
pub fn pose7(p: &IsometryMatrix3<f64>) -> [f64; 7] {
    let q = UnitQuaternion::from_rotation_matrix(&p.rotation);
    let t = p.translation.vector;
    [t.x, t.y, t.z, q.w, q.i, q.j, q.k]
}

/// A box (a wall, an obstacle) in the world frame.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneBox {
    pub name: String,
    pub center: [f64; 3],
    pub half_size: [f64; 3],
    /// Rotation of the box (world from box), as a quaternion w x y z.
    pub rotation: [f64; 4],
    /// A box the arm moves: its pose comes with each sample, in this slot
    /// of [`Sample::bodies`] (`center` and `rotation` are where it starts).
    pub moves: Option<usize>,
}

/// One site's scene: its arm, where it stands, what it plots.
#[derive(Clone, Debug)]
pub struct SiteScene {
    /// `remote` or `operator`.
    pub site: String,
    /// `slave` or `master`.
    pub arm: String,
    pub model: Arc<Model>,
    /// Uniform scale of the arm's drawing (the master drawn through the
    /// map: its position scale s); the placement comes with each sample.
    pub base_scale: f64,
    pub rgba: [u8; 4],
    pub scalar_names: Vec<&'static str>,
    pub arrow_names: Vec<&'static str>,
    pub boxes: Vec<SceneBox>,
    /// A frame drawn as a point (the slave's elbow), with its target when the sample has one.
    pub elbow_frame: Option<usize>,
    /// Radius (m) about the world origin the drawn scene fills (the arm's
    /// reach as drawn, the scene's boxes): the viewer's camera frames it.
    pub extent: f64,
    /// Plots the logger fills with the arm's kinetic energy ½ q̇ᵀ M(q) q̇
    /// (a CRBA, kept off the control thread).
    pub kinetic_energy: Option<KineticEnergyPlot>,
}

/// The radius (m) about the world origin that an arm drawn at `scale`
/// about its base can fill: the shoulder's distance plus the chain's length
/// ([`teleop_core::arm_defaults::workspace`]), and every box's far corner.
pub fn scene_extent(model: &Model, scale: f64, boxes: &[SceneBox]) -> f64 {
    let mut data = Data::new(model);
    let w = teleop_core::arm_defaults::workspace(model, &mut data, &DVector::zeros(model.nv()));
    let arm = scale * (w.shoulder.norm() + w.reach);
    boxes.iter().fold(arm, |r, b| {
        let c = Vector3::from(b.center).norm() + Vector3::from(b.half_size).norm();
        r.max(c)
    })
}

/// Where the logger puts the arm's kinetic energy among the plots.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct KineticEnergyPlot {
    /// The scalar it is plotted as (the control thread leaves it NaN).
    pub index: usize,
    /// A scalar it is added to (a sum of energies the site filled in).
    pub add_to: Option<usize>,
}

/// The control thread's end: a bounded queue to the logger thread.
#[derive(Debug)]
pub struct Viz {
    /// At the faster of the pose and plot rates.
    queue: Handover<Sample>,
    thread: Option<std::thread::JoinHandle<Result<u64, String>>>,
}

impl Viz {
    /// A handle that logs nothing.
    pub fn off() -> Self {
        Self {
            queue: Handover::off(),
            thread: None,
        }
    }

    /// Opens the sink and starts the logging thread (Off: [`Viz::off`]).
    pub fn start(settings: &VizSettings, scene: SiteScene) -> anyhow::Result<Self> {
        if settings.sink == Sink::Off {
            return Ok(Self::off());
        }
        anyhow::ensure!(
            scene.model.nv() <= MAX_DOF,
            "{} has {} joints; the viewer draws at most {MAX_DOF}",
            scene.model.name,
            scene.model.nv()
        );
        let (queue, rx) = Handover::new(
            settings.queue,
            settings.pose_rate_hz.max(settings.plot_rate_hz),
        );
        let s = settings.clone();
        let (opened_tx, opened_rx) = sync_channel::<Result<(), String>>(1);
        let thread = std::thread::Builder::new()
            .name(format!("rerun-{}", scene.site))
            .spawn(move || {
                let rec = match open_sink(&s) {
                    Ok(rec) => {
                        let _ = opened_tx.send(Ok(()));
                        rec
                    }
                    Err(e) => {
                        let _ = opened_tx.send(Err(e.to_string()));
                        return Err(e.to_string());
                    }
                };
                logger(rec, scene, s, rx)
            })?;
        opened_rx
            .recv()
            .map_err(|_| anyhow::anyhow!("rerun logger stopped before opening its sink"))?
            .map_err(anyhow::Error::msg)?;
        Ok(Self {
            queue,
            thread: Some(thread),
        })
    }

    /// Whether the logger wants a sample at `sim_time` (s): at the faster of
    /// the pose and plot rates, on a fixed schedule (which restarts after a
    /// stall longer than one period). False when logging is off.
    #[inline]
    pub fn wants(&self, sim_time: f64) -> bool {
        self.queue.wants(sim_time)
    }

    /// Hands a sample to the logger without waiting or allocating; false
    /// (and counted) when the queue is full.
    pub fn offer(&self, sample: &Sample) -> bool {
        self.queue.offer(sample)
    }

    pub fn is_on(&self) -> bool {
        self.queue.is_on()
    }

    /// Samples the queue refused so far.
    pub fn dropped(&self) -> u64 {
        self.queue.dropped()
    }

    /// Stops the logger, flushes the sink; returns the number of frames posed.
    pub fn finish(mut self) -> anyhow::Result<u64> {
        self.queue.close();
        match self.thread.take() {
            Some(t) => t
                .join()
                .map_err(|_| anyhow::anyhow!("rerun logger panicked"))?
                .map_err(anyhow::Error::msg),
            None => Ok(0),
        }
    }
}

/// Opens the Rerun sink the settings name (not Off).
fn open_sink(settings: &VizSettings) -> anyhow::Result<RecordingStream> {
    let builder = RecordingStreamBuilder::new("teleop").recording_id(settings.recording_id.clone());
    Ok(match &settings.sink {
        Sink::Off => anyhow::bail!("rerun: no sink"),
        Sink::Save(p) => builder
            .save(p)
            .map_err(|e| anyhow::anyhow!("rerun: writing {}: {e}", p.display()))?,
        Sink::Spawn => builder.spawn().map_err(|e| {
            anyhow::anyhow!(
                "rerun: starting a viewer (is `rerun` on PATH? pip install rerun-sdk==0.36.3): {e}"
            )
        })?,
        Sink::Connect(None) => builder
            .connect_grpc()
            .map_err(|e| anyhow::anyhow!("rerun: connecting to the local viewer: {e}"))?,
        Sink::Connect(Some(url)) => builder
            .connect_grpc_opts(url.clone())
            .map_err(|e| anyhow::anyhow!("rerun: connecting to {url}: {e}"))?,
    })
}

fn translation(v: &Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

fn quaternion(r: &nalgebra::Rotation3<f64>) -> rerun::Quaternion {
    let q = UnitQuaternion::from_rotation_matrix(r);
    rerun::Quaternion::from_xyzw([q.i as f32, q.j as f32, q.k as f32, q.w as f32])
}

/// The translation and rotation of a pose packed by [`pose7`] (x y z, w x y z).
fn pose7_parts(p: &[f64; 7]) -> ([f32; 3], rerun::Quaternion) {
    (
        [p[0] as f32, p[1] as f32, p[2] as f32],
        rerun::Quaternion::from_xyzw([p[4] as f32, p[5] as f32, p[6] as f32, p[3] as f32]),
    )
}

fn transform(p: &IsometryMatrix3<f64>) -> rerun::Transform3D {
    rerun::Transform3D::from_translation_rotation(
        translation(&p.translation.vector),
        quaternion(&p.rotation),
    )
}

/// Entity paths of the base and of every body, nested along the chain.
pub fn body_paths(model: &Model, root: &str) -> (String, Vec<String>) {
    let base = format!("{root}/{}", model.base_link);
    let mut out = Vec::with_capacity(model.nv());
    let mut parent = base.clone();
    for j in &model.joints {
        let p = format!("{parent}/{}", j.child_link);
        out.push(p.clone());
        parent = p;
    }
    (base, out)
}

fn log_static_arm(rec: &RecordingStream, scene: &SiteScene, root: &str) -> anyhow::Result<()> {
    let model = &scene.model;
    let (base, bodies) = body_paths(model, root);
    // Links whose mesh is missing, said once for the arm.
    let mut unseen: Vec<&str> = Vec::new();
    for (k, v) in model.visuals.iter().enumerate() {
        let frame = &model.frames[v.frame];
        let (parent, body_from_frame) = match frame.body {
            Some(b) => (&bodies[b], frame.body_from_frame),
            None => (&base, frame.body_from_frame),
        };
        let path = format!("{parent}/visual_{k}_{}", frame.name);
        let placement = body_from_frame * v.frame_from_visual;
        let rgba = v
            .rgba
            .map(|c| {
                [
                    (c[0] * 255.0) as u8,
                    (c[1] * 255.0) as u8,
                    (c[2] * 255.0) as u8,
                    (c[3] * 255.0) as u8,
                ]
            })
            .unwrap_or(scene.rgba);
        let color = rerun::Color::from_unmultiplied_rgba(rgba[0], rgba[1], rgba[2], rgba[3]);
        rec.log_static(path.as_str(), &transform(&placement))?;
        match &v.geometry {
            Geometry::Box { size } => rec.log_static(
                path.as_str(),
                &rerun::Boxes3D::from_sizes([translation(size)])
                    .with_colors([color])
                    .with_fill_mode(rerun::FillMode::Solid),
            )?,
            Geometry::Cylinder { radius, length } => rec.log_static(
                path.as_str(),
                &rerun::Cylinders3D::from_lengths_and_radii([*length as f32], [*radius as f32])
                    .with_colors([color])
                    .with_fill_mode(rerun::FillMode::Solid),
            )?,
            Geometry::Capsule { radius, length } => rec.log_static(
                path.as_str(),
                &rerun::Capsules3D::from_lengths_and_radii([*length as f32], [*radius as f32])
                    .with_translations([[0.0, 0.0, -(*length as f32) / 2.0]])
                    .with_colors([color]),
            )?,
            Geometry::Sphere { radius } => rec.log_static(
                path.as_str(),
                &rerun::Ellipsoids3D::from_radii([*radius as f32])
                    .with_colors([color])
                    .with_fill_mode(rerun::FillMode::Solid),
            )?,
            Geometry::Mesh {
                path: mesh,
                resolved,
                ..
            } => match resolved {
                Some(file) => match rerun::Asset3D::from_file_path(file) {
                    Ok(asset) => rec.log_static(path.as_str(), &asset)?,
                    Err(e) => {
                        tracing::warn!("rerun: mesh {} of {}: {e}", file.display(), frame.name)
                    }
                },
                None => {
                    tracing::debug!("rerun: mesh `{mesh}` of {} not found", frame.name);
                    unseen.push(&frame.name);
                }
            },
        }
    }
    if !unseen.is_empty() {
        tracing::warn!(
            "rerun: {} mesh(es) of {} not found on this machine (links {}); drawn without them",
            unseen.len(),
            model.name,
            unseen.join(", ")
        );
    }
    Ok(())
}

/// Where the viewer draws a scene box.
fn box_path(scene: &SiteScene, b: &SceneBox) -> String {
    format!("{}/environment/{}", scene.site, b.name.replace(' ', "_"))
}

fn log_static_scene(rec: &RecordingStream, scene: &SiteScene) -> anyhow::Result<()> {
    for b in &scene.boxes {
        // A moving box is drawn about its own frame, placed by each sample.
        let (c, r) = match b.moves {
            Some(_) => ([0.0; 3], [1.0, 0.0, 0.0, 0.0]),
            None => (b.center, b.rotation),
        };
        rec.log_static(
            box_path(scene, b),
            &rerun::Boxes3D::from_centers_and_half_sizes(
                [[c[0] as f32, c[1] as f32, c[2] as f32]],
                [[
                    b.half_size[0] as f32,
                    b.half_size[1] as f32,
                    b.half_size[2] as f32,
                ]],
            )
            .with_quaternions([rerun::Quaternion::from_xyzw([
                r[1] as f32,
                r[2] as f32,
                r[3] as f32,
                r[0] as f32,
            ])])
            .with_colors([rerun::Color::from_unmultiplied_rgba(160, 160, 170, 120)])
            .with_fill_mode(rerun::FillMode::Solid)
            .with_labels([b.name.as_str()]),
        )?;
    }
    for name in &scene.scalar_names {
        let short = name.rsplit('/').next().unwrap_or(name);
        rec.log_static(
            format!("{}/plots/{name}", scene.site),
            &rerun::SeriesLines::new().with_names([short]),
        )?;
    }
    Ok(())
}

/// Plot points are sent in columns this often (s of simulated time): one
/// call per series and batch instead of one per point.
const PLOT_BATCH_S: f64 = 0.1;

/// Sends the buffered plot points, one column batch per series, and empties the buffers.
fn flush_plots(
    rec: &RecordingStream,
    scene: &SiteScene,
    plots: &mut [Vec<(f64, f64, f64)>],
) -> anyhow::Result<()> {
    for (name, buf) in scene.scalar_names.iter().zip(plots.iter_mut()) {
        if buf.is_empty() {
            continue;
        }
        let sim = rerun::TimeColumn::new_duration_secs("sim_time", buf.iter().map(|p| p.0));
        let wall =
            rerun::TimeColumn::new_timestamp_secs_since_epoch("wall_time", buf.iter().map(|p| p.1));
        rec.send_columns(
            format!("{}/plots/{name}", scene.site),
            [sim, wall],
            rerun::Scalars::new(buf.iter().map(|p| p.2)).columns_of_unit_batches()?,
        )?;
        buf.clear();
    }
    Ok(())
}

/// The next time on a fixed grid of period `p` after `due`, restarting from
/// `now` after a gap longer than one period: samples that arrive on a coarser
/// grid still average the rate.
fn next_time(due: f64, now: f64, p: f64) -> f64 {
    if now - due > p {
        now + p
    } else {
        due + p
    }
}

fn logger(
    rec: RecordingStream,
    scene: SiteScene,
    settings: VizSettings,
    rx: Receiver<Sample>,
) -> Result<u64, String> {
    let run = || -> anyhow::Result<u64> {
        let root = format!("{}/{}", scene.site, scene.arm);
        rec.log_static("/", &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())?;
        blueprint::send(&rec, blueprint::Eye::framing(scene.extent))?;
        log_static_arm(&rec, &scene, &root)?;
        log_static_scene(&rec, &scene)?;
        let model = scene.model.clone();
        let (base_path, bodies) = body_paths(&model, &root);
        let moving: Vec<(usize, String)> = scene
            .boxes
            .iter()
            .filter_map(|b| {
                b.moves
                    .filter(|k| *k < MAX_BODIES)
                    .map(|k| (k, box_path(&scene, b)))
            })
            .collect();
        let scale = scene.base_scale as f32;
        let mut data = Data::new(&model);
        let mut q = DVector::zeros(model.nv());
        let mut qd = DVector::zeros(model.nv());
        let (mut next_pose, mut next_plot) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
        let mut frames = 0u64;
        let mut plots: Vec<Vec<(f64, f64, f64)>> = vec![Vec::new(); scene.scalar_names.len()];
        let mut next_flush = f64::NEG_INFINITY;
        // The logger polls instead of blocking on the queue: a consumer
        // waiting in `recv` makes every `try_send` of the control thread a
        // wake-up system call (measured: it doubled the tick's median).
        let mut open = true;
        let mut batch: Vec<Sample> = Vec::with_capacity(settings.queue.max(1));
        while open {
            std::thread::sleep(std::time::Duration::from_millis(4));
            loop {
                match rx.try_recv() {
                    Ok(s) => batch.push(s),
                    Err(std::sync::mpsc::TryRecvError::Empty) => break,
                    Err(std::sync::mpsc::TryRecvError::Disconnected) => {
                        open = false;
                        break;
                    }
                }
            }
            for s in batch.drain(..) {
                let pose_due = s.sim_time >= next_pose;
                let plot_due = s.sim_time >= next_plot;
                if !(pose_due || plot_due) {
                    continue;
                }
                let wall = std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map(|d| d.as_secs_f64())
                    .unwrap_or(0.0);
                rec.set_duration_secs("sim_time", s.sim_time);
                rec.set_timestamp_secs_since_epoch("wall_time", wall);
                for i in 0..model.nv() {
                    q[i] = s.q[i];
                    qd[i] = s.qd[i];
                }
                // Forward kinematics at q already in `data` (the CRBA runs it).
                let mut posed = false;
                if plot_due {
                    next_plot = next_time(next_plot, s.sim_time, 1.0 / settings.plot_rate_hz);
                    let mut scalars = s.scalars;
                    if let Some(ke) = scene.kinetic_energy {
                        let t = kinetic_energy(&model, &mut data, &q, &qd);
                        posed = true;
                        scalars[ke.index] = t;
                        if let Some(k) = ke.add_to {
                            scalars[k] += t;
                        }
                    }
                    for (k, buf) in plots.iter_mut().enumerate() {
                        let v = scalars[k];
                        if v.is_finite() {
                            buf.push((s.sim_time, wall, v));
                        }
                    }
                    if s.sim_time >= next_flush {
                        next_flush = s.sim_time + PLOT_BATCH_S;
                        flush_plots(&rec, &scene, &mut plots)?;
                    }
                }
                if pose_due {
                    next_pose = next_time(next_pose, s.sim_time, 1.0 / settings.pose_rate_hz);
                    frames += 1;
                    if !posed {
                        forward_kinematics(&model, &mut data, &q);
                    }
                    let (at, rotation) =
                        pose7_parts(&s.base.unwrap_or([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]));
                    rec.log(
                        base_path.as_str(),
                        &rerun::Transform3D::from_translation_rotation_scale(
                            at,
                            rotation,
                            [scale, scale, scale],
                        ),
                    )?;
                    for (i, path) in bodies.iter().enumerate() {
                        let parent_from_body = if i == 0 {
                            data.base_from_body[0]
                        } else {
                            data.base_from_body[i - 1].inverse() * data.base_from_body[i]
                        };
                        rec.log(path.as_str(), &transform(&parent_from_body))?;
                    }
                    for (b, path) in &moving {
                        let (at, rotation) = pose7_parts(&s.bodies[*b]);
                        rec.log(
                            path.as_str(),
                            &rerun::Transform3D::from_translation_rotation(at, rotation),
                        )?;
                    }
                    if let Some(t) = s.target {
                        let (at, rotation) = pose7_parts(&t);
                        rec.log(
                            format!("{}/target", scene.site),
                            &rerun::Transform3D::from_translation_rotation(at, rotation),
                        )?;
                        rec.log(
                            format!("{}/target", scene.site),
                            &rerun::TransformAxes3D::new(0.08),
                        )?;
                    }
                    if let Some(f) = scene.elbow_frame {
                        let p = teleop_core::kinematics::frame_pose(&model, &data, f)
                            .translation
                            .vector;
                        let mut points = vec![translation(&p)];
                        if let Some(t) = s.elbow_target {
                            points.push([t[0] as f32, t[1] as f32, t[2] as f32]);
                        }
                        let colors = [
                            rerun::Color::from_rgb(240, 160, 40),
                            rerun::Color::from_rgb(40, 200, 120),
                        ];
                        rec.log(
                            format!("{}/elbow", scene.site),
                            &rerun::Points3D::new(points)
                                .with_radii([0.02])
                                .with_colors(colors)
                                .with_labels(["elbow", "elbow target"]),
                        )?;
                    }
                    for (k, name) in scene.arrow_names.iter().enumerate() {
                        let a = s.arrows[k];
                        let path = format!("{}/arrows/{name}", scene.site);
                        if a.shown {
                            rec.log(
                                path,
                                &rerun::Arrows3D::from_vectors([[
                                    a.vector[0] as f32,
                                    a.vector[1] as f32,
                                    a.vector[2] as f32,
                                ]])
                                .with_origins([[
                                    a.origin[0] as f32,
                                    a.origin[1] as f32,
                                    a.origin[2] as f32,
                                ]])
                                .with_colors([{
                                    let [r, g, b] = ARROW_COLORS[k % ARROW_COLORS.len()];
                                    rerun::Color::from_rgb(r, g, b)
                                }])
                                .with_labels([*name]),
                            )?;
                        } else {
                            rec.log(path, &rerun::Clear::flat())?;
                        }
                    }
                }
            }
        }
        flush_plots(&rec, &scene, &mut plots)?;
        rec.flush_blocking()
            .map_err(|e| anyhow::anyhow!("rerun: flushing: {e}"))?;
        Ok(frames)
    };
    run().map_err(|e| e.to_string())
}
