//! The layering ARCHITECTURE.md states, checked on the source: each top-level module of
//! src/ imports (`crate::X`) only from the modules below it.

use std::collections::BTreeSet;
use std::path::Path;

/// The library's top-level modules, lowest layer first: each may import only modules
/// before it. Mirrors ARCHITECTURE.md's picture (`sys` and `ipc` share a row there; `sys`
/// comes first because `ipc` uses its clock).
pub(crate) const LAYERS: &[&str] = &[
    "kinematics",
    "solver",
    "collision",
    "config",
    "contract",
    "ros2",
    "servo",
    "sys",
    "ipc",
    "histograms",
    "recording",
    "daemon",
    "cli",
    "adapters",
    "bridge",
    "tools",
];

pub(crate) fn sources(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            sources(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// Every `crate::NAME` in the module's files.
fn imports(module: &str) -> BTreeSet<String> {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    let dir = src.join(module);
    if dir.is_dir() {
        sources(&dir, &mut files);
    }
    let file = src.join(format!("{module}.rs"));
    if file.is_file() {
        files.push(file);
    }
    assert!(!files.is_empty(), "module {module} has no source");
    let mut found = BTreeSet::new();
    for f in files {
        let text = std::fs::read_to_string(&f).unwrap();
        for (i, _) in text.match_indices("crate::") {
            let name: String = text[i + 7..]
                .chars()
                .take_while(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || *c == '_')
                .collect();
            if !name.is_empty() && name != module {
                found.insert(name);
            }
        }
    }
    found
}

#[test]
fn imports_point_down_the_layers() {
    // The scanner sees imports at all (tools start children with cli's types).
    assert!(imports("tools").contains("cli"));
    for (i, module) in LAYERS.iter().enumerate() {
        let allowed = &LAYERS[..i];
        for import in imports(module) {
            assert!(
                allowed.contains(&import.as_str()),
                "src/{module} imports crate::{import}, which is not below it (ARCHITECTURE.md)"
            );
        }
    }
}

/// The table covers every module of the library.
#[test]
fn every_module_is_placed() {
    let lib = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("src/lib.rs")).unwrap();
    let declared: BTreeSet<&str> = lib
        .lines()
        .filter_map(|l| l.strip_prefix("pub mod ")?.strip_suffix(';'))
        .collect();
    let placed: BTreeSet<&str> = LAYERS.iter().copied().collect();
    assert_eq!(declared, placed);
}
