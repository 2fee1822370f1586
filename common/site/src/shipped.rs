//! The repository's shipped configuration and robots: found on disk, or
//! embedded in the program, so `operator-site demo` runs from any folder and
//! after `cargo install`.
//!
//! A relative path is looked up (1) as given, from the working folder; (2) in
//! the repository the program was built from (or `$TELEOP_REPOSITORY`);
//! (3) among the files embedded at build time (`config/…`, `robots/…`). An
//! absolute path is read as is.

use std::borrow::Cow;
use std::path::{Path, PathBuf};

/// The repository this program was built from, or `$TELEOP_REPOSITORY`
/// when set (a folder laid out like it: `config/`, `robots/`).
pub fn repository() -> PathBuf {
    match std::env::var_os("TELEOP_REPOSITORY") {
        Some(dir) => PathBuf::from(dir),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("../.."),
    }
}

/// Every shipped file, by its path in the repository.
pub const FILES: &[(&str, &str)] = &[
    (
        "config/operator.toml",
        include_str!("../../../config/operator.toml"),
    ),
    (
        "config/remote.toml",
        include_str!("../../../config/remote.toml"),
    ),
    (
        "config/scenarios/adaptive.toml",
        include_str!("../../../config/scenarios/adaptive.toml"),
    ),
    (
        "config/scenarios/box_push.toml",
        include_str!("../../../config/scenarios/box_push.toml"),
    ),
    (
        "config/scenarios/circle.toml",
        include_str!("../../../config/scenarios/circle.toml"),
    ),
    (
        "config/scenarios/clutch.toml",
        include_str!("../../../config/scenarios/clutch.toml"),
    ),
    (
        "config/scenarios/elbow_obstacle.toml",
        include_str!("../../../config/scenarios/elbow_obstacle.toml"),
    ),
    (
        "config/scenarios/free_motion.toml",
        include_str!("../../../config/scenarios/free_motion.toml"),
    ),
    (
        "config/scenarios/joint_limit.toml",
        include_str!("../../../config/scenarios/joint_limit.toml"),
    ),
    (
        "config/scenarios/release.toml",
        include_str!("../../../config/scenarios/release.toml"),
    ),
    (
        "config/scenarios/soak.toml",
        include_str!("../../../config/scenarios/soak.toml"),
    ),
    (
        "config/scenarios/wall.toml",
        include_str!("../../../config/scenarios/wall.toml"),
    ),
    (
        "config/joints/geared_joint.toml",
        include_str!("../../../config/joints/geared_joint.toml"),
    ),
    (
        "robots/master6.urdf",
        include_str!("../../../robots/master6.urdf"),
    ),
    (
        "robots/slave7.urdf",
        include_str!("../../../robots/slave7.urdf"),
    ),
];

/// A file's text and where it was found.
#[derive(Clone, Debug)]
pub struct Source {
    pub text: Cow<'static, str>,
    /// The file read, or `embedded:<path>` for an embedded one.
    pub origin: String,
    /// The folder relative paths inside the file are resolved against.
    pub dir: PathBuf,
}

/// Why a file could not be had.
#[derive(Debug, thiserror::Error)]
pub enum ShippedError {
    #[error("{path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: no such file (looked in the working folder and in {repository}; not a shipped file either)")]
    Missing { path: String, repository: String },
}

/// Where `path` is on disk ((1) and (2) of the module doc), if it is.
pub fn locate(path: &Path) -> Option<PathBuf> {
    if path.is_file() || path.is_absolute() {
        return path.is_file().then(|| path.to_path_buf());
    }
    let in_repo = repository().join(path);
    in_repo.is_file().then_some(in_repo)
}

/// The embedded text of a shipped file (`config/operator.toml`, …).
pub fn embedded(path: &Path) -> Option<&'static str> {
    let key = path.to_str()?.trim_start_matches("./");
    FILES.iter().find(|(p, _)| *p == key).map(|(_, t)| *t)
}

/// [`embedded`], saying so: the user learns which copy a run used.
fn built_in(path: &Path) -> Option<&'static str> {
    let text = embedded(path)?;
    tracing::info!(
        "{}: not found on disk; using the copy built into the program",
        path.display()
    );
    Some(text)
}

/// Loads a robot model from `path` as the module doc says; an error names
/// the file and what is wrong in it.
pub fn load_model(
    path: &Path,
    chain: &teleop_core::ChainSpec,
) -> Result<teleop_core::Model, ModelLoadError> {
    let named = |source| ModelLoadError {
        path: path.display().to_string(),
        source,
    };
    match locate(path) {
        Some(found) => teleop_core::Model::from_urdf_file(&found, chain).map_err(named),
        None => match built_in(path) {
            Some(text) => teleop_core::Model::from_urdf_str(text, chain, None).map_err(named),
            None => Err(named(teleop_core::ModelError::Io {
                path: path.to_path_buf(),
                source: std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    format!(
                        "no such file (looked in the working folder and in {}; not a shipped file either)",
                        repository().display()
                    ),
                ),
            })),
        },
    }
}

/// A model that could not be loaded, and from which file.
#[derive(Debug, thiserror::Error)]
#[error("loading {path}: {source}")]
pub struct ModelLoadError {
    pub path: String,
    pub source: teleop_core::ModelError,
}

/// Reads `path` as the module doc says.
pub fn read(path: &Path) -> Result<Source, ShippedError> {
    if let Some(found) = locate(path) {
        let text = std::fs::read_to_string(&found).map_err(|source| ShippedError::Read {
            path: found.display().to_string(),
            source,
        })?;
        let dir = found.parent().map(Path::to_path_buf).unwrap_or_default();
        return Ok(Source {
            text: Cow::Owned(text),
            origin: found.display().to_string(),
            dir,
        });
    }
    match built_in(path) {
        Some(text) => Ok(Source {
            text: Cow::Borrowed(text),
            origin: format!("embedded:{}", path.display()),
            dir: std::env::current_dir().unwrap_or_default(),
        }),
        None => Err(ShippedError::Missing {
            path: path.display().to_string(),
            repository: repository().display().to_string(),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shipped_file_is_embedded_as_it_is_on_disk() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        for (path, text) in FILES {
            let on_disk = std::fs::read_to_string(root.join(path)).unwrap();
            assert_eq!(&on_disk, text, "{path}");
        }
        // And every file of those folders is embedded.
        for dir in ["config", "config/scenarios", "config/joints", "robots"] {
            for entry in std::fs::read_dir(root.join(dir)).unwrap() {
                let p = entry.unwrap().path();
                if p.is_file() {
                    let name = format!("{dir}/{}", p.file_name().unwrap().to_string_lossy());
                    assert!(
                        FILES.iter().any(|(f, _)| *f == name),
                        "{name} is not in shipped::FILES"
                    );
                }
            }
        }
        assert!(embedded(Path::new("config/operator.toml")).is_some());
        assert!(embedded(Path::new("robots/slave7.urdf")).is_some());
    }

    #[test]
    fn a_missing_file_names_where_it_was_looked_for() {
        let e = read(Path::new("config/nowhere.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("config/nowhere.toml") && e.contains("working folder"),
            "{e}"
        );
    }
}
