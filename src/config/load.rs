//! Loading a configuration: the files read through a size bound, the TOML parsed into the
//! raw schema, the command-line overrides applied, the URDF read when the file names one,
//! and the whole validated into a [`Config`]; every error names the file, the key and
//! the reason.

use std::path::{Path, PathBuf};

use super::mesh_fit::{ReadMesh, fit_mesh_links};
use super::{
    Config, ConfigError, ConfigSource, DEFAULT_CONFIG_NAME, DEFAULT_CONFIG_TOML, Overrides, RecordedConfig,
    URDF_DEFAULTS_TOML, URDF_NAME_PLACEHOLDER, raw, urdf, validate,
};

/// A configuration file larger than this is refused unread (the shipped ones are 2-6 KiB).
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;
/// A URDF larger than this is refused unread: a robot's description without inline meshes
/// is tens of KiB (the shipped ones 6-15 KiB), a large one with every Gazebo extension a
/// few hundred.
pub const MAX_URDF_BYTES: u64 = 4 << 20;

/// The text of `path`, read up to `max` bytes: a larger file (or an endless one, such as
/// /dev/zero) is refused without reading it whole.
pub fn read_bounded(path: &Path, max: u64) -> Result<String, String> {
    let bytes = read_bytes_bounded(path, max, "a configuration or robot description")?;
    String::from_utf8(bytes).map_err(|e| format!("not UTF-8 text: {e}"))
}

/// The bytes of `path`, at most `max` of them: a file larger than that, or not a regular
/// file (a FIFO, /dev/zero), is refused before it is read whole; `what` says what the
/// caller expected, for the error.
pub fn read_bytes_bounded(path: &Path, max: u64, what: &str) -> Result<Vec<u8>, String> {
    use std::io::Read as _;
    let mut bytes = Vec::new();
    open_bounded(path, max, what)?
        .read_to_end(&mut bytes)
        .map_err(|e| format!("cannot read: {e}"))?;
    if bytes.len() as u64 > max {
        return Err(too_large(max, what));
    }
    Ok(bytes)
}

/// `path` opened for reading at most `max + 1` bytes (a file that grows past `max` while
/// it is read ends there): refused when it is not a regular file or already larger.
pub fn open_bounded(path: &Path, max: u64, what: &str) -> Result<std::io::Take<std::fs::File>, String> {
    use std::io::Read as _;
    let file = std::fs::File::open(path).map_err(|e| format!("cannot read: {e}"))?;
    let meta = file.metadata().map_err(|e| format!("cannot read: {e}"))?;
    if !meta.is_file() {
        return Err(format!("not a regular file: not {what} this program reads"));
    }
    if meta.len() > max {
        return Err(too_large(max, what));
    }
    Ok(file.take(max + 1))
}

fn too_large(max: u64, what: &str) -> String {
    format!("larger than {} MiB: not {what} this program reads", max >> 20)
}

impl Config {
    /// Loads a TOML file, or a URDF with default settings, or the embedded default.
    pub fn load(source: &ConfigSource, overrides: &Overrides) -> Result<Self, ConfigError> {
        match (&source.config, &source.urdf) {
            (Some(_), Some(_)) => Err(ConfigError {
                file: "(command line)".into(),
                key: "--urdf".into(),
                reason: "conflicts with --config: name the URDF in the TOML's [robot] urdf".into(),
            }),
            (None, None) => Self::from_toml(DEFAULT_CONFIG_TOML, DEFAULT_CONFIG_NAME, overrides),
            (Some(p), None) => {
                let name = p.display().to_string();
                let text = read_bounded(p, MAX_CONFIG_BYTES).map_err(|reason| ConfigError {
                    file: name.clone(),
                    key: "(file)".into(),
                    reason,
                })?;
                let dir = p.parent().unwrap_or(Path::new(""));
                let raw = parse_raw(&text, &name)?;
                let files = Files {
                    read_urdf: &read_urdf,
                    read_mesh: &read_mesh,
                    mesh_path: source.mesh_path.clone(),
                };
                finish(raw, &name, dir, overrides, false, &files)
            }
            (None, Some(u)) => {
                let name = format!("<--urdf {} with config/urdf_defaults.toml>", u.display());
                let mut raw = parse_raw(URDF_DEFAULTS_TOML, &name)?;
                raw.robot.urdf = Some(u.display().to_string());
                raw.robot.base_link = source.base_link.clone();
                raw.robot.tip_link = source.tip_link.clone();
                let files = Files {
                    read_urdf: &read_urdf,
                    read_mesh: &read_mesh,
                    mesh_path: source.mesh_path.clone(),
                };
                finish(raw, &name, Path::new(""), overrides, true, &files)
            }
        }
    }

    /// The embedded default, which is known to be valid (a test checks it).
    pub fn default_irb1400() -> Self {
        Self::from_toml(DEFAULT_CONFIG_TOML, DEFAULT_CONFIG_NAME, &Overrides::default())
            .expect("embedded default config is valid")
    }

    /// TOML text named `file`; a `[robot] urdf` path is relative to the current directory.
    pub fn from_toml(text: &str, file: &str, overrides: &Overrides) -> Result<Self, ConfigError> {
        let raw = parse_raw(text, file)?;
        let files = Files {
            read_urdf: &read_urdf,
            read_mesh: &read_mesh,
            mesh_path: Vec::new(),
        };
        finish(raw, file, Path::new(""), overrides, false, &files)
    }

    /// The configuration a recording stored ([`Config::recorded`]): the file schema after
    /// the command line's overrides, as JSON, and the URDF's text. Every check runs again,
    /// so a recording from an older version that this one would refuse is refused here
    /// too; `file` names the recording in errors.
    pub fn from_recorded(recorded: &RecordedConfig, file: &str) -> Result<Self, ConfigError> {
        let raw: raw::RawConfig = serde_json::from_str(&recorded.raw_json).map_err(|e| ConfigError {
            file: file.to_string(),
            key: "(recorded configuration)".into(),
            reason: e.to_string(),
        })?;
        let urdf = recorded.urdf.clone();
        // The same cap as a URDF file's: what a recording stores is any file's text.
        let stored = move |_: &Path| match &urdf {
            None => Err("the recording holds no URDF".to_string()),
            Some(u) if u.len() as u64 > MAX_URDF_BYTES => {
                Err(too_large(MAX_URDF_BYTES, "a robot description"))
            }
            Some(u) => Ok(u.clone()),
        };
        // A recording holds the bodies fitted to meshes as [[collision.bodies]], so no
        // mesh is read again.
        let no_mesh = |_: &Path| Err("a recording holds no mesh".to_string());
        let files = Files {
            read_urdf: &stored,
            read_mesh: &no_mesh,
            mesh_path: Vec::new(),
        };
        // The stored URDF is named as inside the recording: "REC (recorded configuration)/X.urdf".
        finish(raw, file, Path::new(file), &Overrides::default(), false, &files)
    }
}

fn read_urdf(path: &Path) -> Result<String, String> {
    read_bounded(path, MAX_URDF_BYTES)
}

fn read_mesh(path: &Path) -> Result<Vec<crate::collision::fit::Triangle>, String> {
    super::mesh::read(path)
}

/// The files a configuration names, and how they are read (from disk at load, from the
/// recording at replay).
struct Files<'a> {
    read_urdf: &'a dyn Fn(&Path) -> Result<String, String>,
    read_mesh: ReadMesh<'a>,
    /// `--mesh-path`: folders searched for `package://` meshes before `robot.mesh_path`.
    mesh_path: Vec<PathBuf>,
}

fn parse_raw(text: &str, file: &str) -> Result<raw::RawConfig, ConfigError> {
    let err = |key: &str, reason: String| ConfigError {
        file: file.to_string(),
        key: key.to_string(),
        reason,
    };
    let de = toml::Deserializer::parse(text).map_err(|e| err("(syntax)", describe(text, &e)))?;
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let key = if path == "." || path.is_empty() {
            "(top level)".to_string()
        } else {
            path
        };
        err(&key, describe(text, e.inner()))
    })
}

/// Overrides, the URDF (read relative to `dir`), then every check. `name_from_urdf`: the
/// robot is named after the URDF's `<robot name>` (unless `--robot` names it).
fn finish(
    mut raw: raw::RawConfig,
    file: &str,
    dir: &Path,
    overrides: &Overrides,
    name_from_urdf: bool,
    files: &Files,
) -> Result<Config, ConfigError> {
    let err = |key: &str, reason: String| ConfigError {
        file: file.to_string(),
        key: key.to_string(),
        reason,
    };
    let applied = overrides.apply(&mut raw);
    let urdf = match raw.robot.urdf.clone() {
        None => None,
        Some(rel) => {
            if !raw.joints.is_empty() {
                return Err(err(
                    "joints",
                    "a DH table and robot.urdf both describe the kinematics: keep one".into(),
                ));
            }
            let path = dir.join(&rel);
            let shown = path.display().to_string();
            let text = (files.read_urdf)(&path).map_err(|e| ConfigError {
                file: shown.clone(),
                key: "(file)".into(),
                reason: format!("the URDF (robot.urdf = {rel:?}): {e}"),
            })?;
            let chain = urdf::chain(
                &text,
                raw.robot.base_link.as_deref(),
                raw.robot.tip_link.as_deref(),
            )
            .map_err(|e| ConfigError {
                file: shown.clone(),
                key: e.element,
                reason: e.reason,
            })?;
            if name_from_urdf && overrides.robot_name.is_none() && raw.robot.name == URDF_NAME_PLACEHOLDER {
                raw.robot.name = service_name(&chain.robot_name);
            }
            let mut search = files.mesh_path.clone();
            search.extend(raw.robot.mesh_path.iter().map(|m| dir.join(m)));
            fit_mesh_links(&mut raw, &chain, &path, &search, files.read_mesh)?;
            Some((shown, chain, text))
        }
    };
    if urdf.is_none() && !raw.joint_limits.is_empty() {
        return Err(err(
            "joint_limits",
            "per-joint limit tables apply to URDF models; a DH table has its limits in [[joints]]".into(),
        ));
    }
    let demo_scenario = raw.demo.as_ref().map(|d| {
        let s = &d.scenario;
        if s.contains('/') || s.ends_with(".toml") {
            dir.join(s).display().to_string()
        } else {
            s.clone()
        }
    });
    // What a recording stores to rebuild this configuration (`replay`): the schema with
    // the overrides applied, and the URDF's text rather than its path.
    let recorded = RecordedConfig {
        raw_json: serde_json::to_string(&raw).map_err(|e| err("(configuration)", e.to_string()))?,
        urdf: urdf.as_ref().map(|(_, _, text)| text.clone()),
    };
    let urdf = urdf.map(|(shown, chain, _)| (shown, chain));
    let mut config = validate::validate(raw, urdf.as_ref()).map_err(|e| match e.file {
        Some(f) => ConfigError {
            file: f,
            key: e.key,
            reason: e.reason,
        },
        // A value that came from the command line is reported under its flag.
        None => match applied.iter().find(|(k, _)| e.key.starts_with(k)) {
            Some((_, flag)) => err(&format!("{flag} (overrides {})", e.key), e.reason),
            None => err(&e.key, e.reason),
        },
    })?;
    config.source = file.to_string();
    config.demo_scenario = demo_scenario;
    config.recorded = std::sync::Arc::new(recorded);
    Ok(config)
}

/// A URDF robot name as a service-name component: lower case, `[a-z0-9_-]`, at most 32.
fn service_name(urdf_name: &str) -> String {
    let s: String = urdf_name
        .to_lowercase()
        .chars()
        .map(|c| {
            if matches!(c, 'a'..='z' | '0'..='9' | '_' | '-') {
                c
            } else {
                '_'
            }
        })
        .take(32)
        .collect();
    if s.is_empty() { "robot".into() } else { s }
}

/// One-line form of a toml/serde error: its message and the line it points at.
fn describe(text: &str, e: &toml::de::Error) -> String {
    let message = e.message().trim().replace('\n', " ");
    match e.span() {
        Some(span) => {
            let line = text[..span.start.min(text.len())].matches('\n').count() + 1;
            format!("{message} (line {line})")
        }
        None => message,
    }
}
