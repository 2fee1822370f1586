//! The viewer's layout, sent by both sites: the 3-D view of both arms on
//! the left with its camera framing them, the plots grouped on the right
//! (forces, tracking, link, passivity, Liapunov, redundancy; in each group
//! one view per site, so each view has one scale), and the simulated-time
//! timeline selected; the side panels start collapsed.
//!
//! Written with the blueprint archetypes rather than `rerun::blueprint`'s
//! builder: the builder (0.36) has no way to set a 3-D view's eye, and the
//! default eye, taken from the scene's bounds on the first frame, starts
//! inside the arms. The ids are fixed, so both sites' blueprints are the
//! same layout whichever arrives last.

use rerun::external::re_log_types::{BlueprintActivationCommand, RecordingId};
use rerun::external::re_sdk_types::blueprint::archetypes::{
    ContainerBlueprint, EyeControls3D, PanelBlueprint, TimePanelBlueprint, ViewBlueprint,
    ViewContents, ViewportBlueprint,
};
use rerun::external::re_sdk_types::blueprint::components::{
    AutoLayout, AutoViews, ColumnShare, ContainerKind, Eye3DKind, GridColumns, IncludedContent,
    PanelState, QueryExpression, RootContainer, TimelineName, ViewClass,
};
use rerun::external::re_sdk_types::components::{Name, Position3D, Vector3D};
use rerun::external::re_sdk_types::datatypes::{Bool, Float32, UInt32};
use rerun::{RecordingStream, RecordingStreamBuilder};

/// The plot groups (`<site>/plots/<group>/…`), in the order they are laid out,
/// with the sites that plot each.
pub const PLOT_GROUPS: [(&str, &[&str]); 6] = [
    ("forces", &["remote", "operator"]),
    ("tracking", &["remote", "operator"]),
    ("link", &["remote", "operator"]),
    ("passivity", &["remote", "operator"]),
    ("liapunov", &["operator"]),
    ("redundancy", &["remote"]),
];

/// Where the 3-D view's camera starts: it looks at the part of a scene of
/// radius `extent` (m) about the world origin (the slave's base, where both
/// arms are drawn) where the arms work, from the front-right and above,
/// 1.3 `extent` away (the extent is the arm stretched out; the arms work
/// well inside it).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Eye {
    pub position: [f32; 3],
    pub look_target: [f32; 3],
}

impl Eye {
    pub fn framing(extent: f64) -> Self {
        let r = extent.max(0.2) as f32;
        let look_target = [0.3 * r, 0.0, 0.25 * r];
        // Along (1, -0.9, 0.55): a diagonal seen from above the table.
        let dir = [1.0f32, -0.9, 0.55];
        let n = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]).sqrt();
        let d = 1.3 * r / n;
        Self {
            position: [
                look_target[0] + d * dir[0],
                look_target[1] + d * dir[1],
                look_target[2] + d * dir[2],
            ],
            look_target,
        }
    }
}

/// A fixed id for the `k`-th part of the layout, written as a UUID.
fn id(k: u8) -> ([u8; 16], String) {
    let mut b = *b"teleop-layout-\0\0";
    b[15] = k;
    let h: String = b.iter().map(|x| format!("{x:02x}")).collect();
    let text = format!(
        "{}-{}-{}-{}-{}",
        &h[0..8],
        &h[8..12],
        &h[12..16],
        &h[16..20],
        &h[20..32]
    );
    (b, text)
}

/// The blueprint store's messages for a viewer: the layout of the module doc.
fn log_layout(bp: &RecordingStream, eye: Eye) -> rerun::RecordingStreamResult<()> {
    bp.set_time_sequence("blueprint", 0);
    let mut next = 0u8;
    let mut fresh = || {
        next += 1;
        id(next)
    };
    let view = |bp: &RecordingStream,
                path: &str,
                class: &str,
                name: &str,
                origin: &str|
     -> rerun::RecordingStreamResult<()> {
        bp.log(
            format!("{path}/ViewContents"),
            &ViewContents::new([QueryExpression("$origin/**".into())]),
        )?;
        bp.log(
            path,
            &ViewBlueprint::new(ViewClass(class.into()))
                .with_display_name(Name(name.into()))
                .with_space_origin(origin),
        )
    };
    let container = |bp: &RecordingStream,
                     id: &str,
                     kind: ContainerKind,
                     name: Option<&str>,
                     contents: &[String],
                     shares: Option<&[f32]>,
                     columns: Option<u32>|
     -> rerun::RecordingStreamResult<String> {
        let mut arch = ContainerBlueprint::new(kind)
            .with_contents(contents.iter().map(|c| IncludedContent(c.as_str().into())));
        if let Some(n) = name {
            arch = arch.with_display_name(Name(n.into()));
        }
        if let Some(s) = shares {
            arch = arch.with_col_shares(s.iter().map(|&x| ColumnShare(Float32(x))));
        }
        if let Some(c) = columns {
            arch = arch.with_grid_columns(GridColumns(UInt32(c)));
        }
        let path = format!("container/{id}");
        bp.log(path.as_str(), &arch)?;
        Ok(path)
    };

    let (_, scene_id) = fresh();
    let scene = format!("view/{scene_id}");
    view(bp, &scene, "3D", "both arms", "/")?;
    bp.log(
        format!("{scene}/EyeControls3D"),
        &EyeControls3D::new()
            .with_kind(Eye3DKind::Orbital)
            .with_position(Position3D::from(eye.position))
            .with_look_target(Position3D::from(eye.look_target))
            .with_eye_up(Vector3D::from([0.0, 0.0, 1.0])),
    )?;

    let mut groups = Vec::new();
    for (group, sites) in PLOT_GROUPS {
        let mut views = Vec::new();
        for site in sites {
            let (_, v) = fresh();
            let path = format!("view/{v}");
            view(
                bp,
                &path,
                "TimeSeries",
                &format!("{site}: {group}"),
                &format!("{site}/plots/{group}"),
            )?;
            views.push(path);
        }
        let (_, g) = fresh();
        groups.push(container(
            bp,
            &g,
            ContainerKind::Vertical,
            Some(group),
            &views,
            None,
            None,
        )?);
    }
    let (_, grid) = fresh();
    let plots = container(
        bp,
        &grid,
        ContainerKind::Grid,
        Some("plots"),
        &groups,
        None,
        Some(3),
    )?;
    let (root_bytes, root) = fresh();
    container(
        bp,
        &root,
        ContainerKind::Horizontal,
        None,
        &[scene, plots],
        Some(&[2.0, 3.0]),
        None,
    )?;
    bp.log(
        "viewport",
        &ViewportBlueprint::new()
            .with_root_container(RootContainer(root_bytes.into()))
            .with_auto_layout(AutoLayout(Bool(false)))
            .with_auto_views(AutoViews(Bool(false))),
    )?;
    // The side panels (the blueprint's tree, the selection) start collapsed:
    // the window is the arms and the plots; each opens with one click.
    for panel in ["blueprint_panel", "selection_panel"] {
        bp.log(
            panel,
            &PanelBlueprint::new().with_state(PanelState::Collapsed),
        )?;
    }
    bp.log(
        "time_panel",
        &TimePanelBlueprint::new().with_timeline(TimelineName("sim_time".into())),
    )
}

/// Sends the layout to `rec`'s viewer or file, active and the default.
pub fn send(rec: &RecordingStream, eye: Eye) -> anyhow::Result<()> {
    let app = rec
        .store_info()
        .map(|info| info.application_id().clone())
        .unwrap_or_else(|| "teleop".into());
    let (bp, storage) = RecordingStreamBuilder::new(app)
        .recording_id(RecordingId::random())
        .blueprint()
        .memory()?;
    log_layout(&bp, eye)?;
    bp.flush_blocking()
        .map_err(|e| anyhow::anyhow!("rerun: the layout: {e}"))?;
    let msgs = storage.take();
    let blueprint_id = msgs
        .first()
        .map(|m| m.store_id().clone())
        .ok_or_else(|| anyhow::anyhow!("rerun: the layout has no messages"))?;
    rec.send_blueprint(
        msgs,
        BlueprintActivationCommand {
            blueprint_id,
            make_active: true,
            make_default: true,
        },
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_are_uuids_and_distinct() {
        let (a, ta) = id(1);
        let (b, tb) = id(2);
        assert_ne!(a, b);
        assert_eq!(ta.len(), 36);
        assert_eq!(ta.matches('-').count(), 4);
        assert_ne!(ta, tb);
    }

    #[test]
    fn the_eye_sees_the_scene_from_outside_it() {
        for extent in [0.5, 1.0, 1.8] {
            let e = Eye::framing(extent);
            let d: f32 = (0..3)
                .map(|i| (e.position[i] - e.look_target[i]).powi(2))
                .sum::<f32>()
                .sqrt();
            // Outside the scene's sphere about the origin, 1.3 extents from its target.
            let from_origin: f32 = e.position.iter().map(|x| x * x).sum::<f32>().sqrt();
            assert!(from_origin > extent as f32, "{from_origin} for {extent}");
            assert!((d - 1.3 * extent as f32).abs() < 1e-4, "{d} for {extent}");
            assert!(e.position[2] > e.look_target[2], "seen from above");
        }
    }
}
