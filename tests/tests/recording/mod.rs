//! Reading Rerun recordings back with Rerun's own decoder (shared by the
//! tests that check what the sites log).

// Each test file that includes it reads a part.
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::PathBuf;

use re_chunk::Chunk;
use re_log_types::LogMsg;

/// What one entity carries over a recording (temporal rows on `sim_time`).
#[derive(Debug, Default)]
pub struct Entity {
    /// (sim time ns, translation, quaternion xyzw) of each Transform3D row.
    pub transforms: Vec<(i64, [f32; 3], [f32; 4])>,
    pub static_transform: Option<([f32; 3], [f32; 4])>,
    /// (sim time ns, value) of each scalar row.
    pub scalars: Vec<(i64, f64)>,
    pub arrows: usize,
    pub boxes: usize,
    pub points: usize,
}

fn component(chunk: &Chunk, name: &str) -> Option<re_chunk::ComponentIdentifier> {
    chunk
        .component_descriptors()
        .find(|d| d.component.as_str() == name)
        .map(|d| d.component)
}

/// Decodes every file (one recording) into per-entity contents.
pub fn read(files: &[PathBuf]) -> (BTreeMap<String, Entity>, std::collections::BTreeSet<String>) {
    let mut out: BTreeMap<String, Entity> = BTreeMap::new();
    let mut recordings = std::collections::BTreeSet::new();
    for f in files {
        let reader = std::io::BufReader::new(std::fs::File::open(f).unwrap());
        let decoder = re_log_encoding::DecoderApp::decode_eager(reader)
            .unwrap_or_else(|e| panic!("{f:?} is not an .rrd: {e}"));
        for msg in decoder {
            let msg = msg.unwrap_or_else(|e| panic!("decoding {f:?}: {e}"));
            let LogMsg::ArrowMsg(store, arrow) = msg else {
                continue;
            };
            if store.kind() != re_log_types::StoreKind::Recording {
                continue;
            }
            recordings.insert(store.recording_id().to_string());
            let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
            let path = chunk.entity_path().to_string();
            let e = out
                .entry(path.trim_start_matches('/').to_string())
                .or_default();
            let times: Vec<i64> = chunk
                .timelines()
                .get(&re_log_types::TimelineName::from_static_str("sim_time"))
                .map(|c| c.times_raw().to_vec())
                .unwrap_or_default();
            if let (Some(t), Some(q)) = (
                component(&chunk, "Transform3D:translation"),
                component(&chunk, "Transform3D:quaternion"),
            ) {
                let ts: Vec<_> = chunk.iter_slices::<[f32; 3]>(t).collect();
                let qs: Vec<_> = chunk.iter_slices::<[f32; 4]>(q).collect();
                for (k, (t, q)) in ts.iter().zip(&qs).enumerate() {
                    if let (Some(t), Some(q)) = (t.first(), q.first()) {
                        match times.get(k) {
                            Some(time) => e.transforms.push((*time, *t, *q)),
                            None => e.static_transform = Some((*t, *q)),
                        }
                    }
                }
            }
            if let Some(s) = component(&chunk, "Scalars:scalars") {
                for (k, v) in chunk.iter_slices::<f64>(s).enumerate() {
                    if let (Some(v), Some(t)) = (v.first(), times.get(k)) {
                        e.scalars.push((*t, *v));
                    }
                }
            }
            if let Some(v) = component(&chunk, "Arrows3D:vectors") {
                e.arrows += chunk
                    .iter_slices::<[f32; 3]>(v)
                    .filter(|v| !v.is_empty())
                    .count();
            }
            if let Some(p) = component(&chunk, "Points3D:positions") {
                e.points += chunk
                    .iter_slices::<[f32; 3]>(p)
                    .filter(|v| !v.is_empty())
                    .count();
            }
            if component(&chunk, "Boxes3D:half_sizes").is_some() {
                e.boxes += 1;
            }
        }
    }
    for e in out.values_mut() {
        e.transforms.sort_by_key(|t| t.0);
    }
    (out, recordings)
}
