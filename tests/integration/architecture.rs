//! ARCHITECTURE.md kept true to the tree: every file under src/ is named in the section of
//! its folder, every folder has a section, the layer picture lists the layers in the order
//! `layers.rs` checks, and a contract version it quotes is `CONTRACT_VERSION`.

use std::path::{Path, PathBuf};

use super::layers::{LAYERS, sources};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn architecture() -> String {
    std::fs::read_to_string(root().join("ARCHITECTURE.md")).unwrap()
}

/// The text of the section whose heading is `src/DIR/` (up to the next heading), if any.
fn section<'a>(doc: &'a str, dir: &str) -> Option<&'a str> {
    let heading = format!("\n### `src/{dir}/`\n");
    let start = doc.find(&heading)? + heading.len();
    let end = doc[start..].find("\n#").map_or(doc.len(), |e| start + e);
    Some(&doc[start..end])
}

/// What a section must name for each file under src/: the path relative to its top
/// folder, in backticks; files directly in src/ by their `src/` path anywhere.
fn missing_names(doc: &str) -> Vec<String> {
    let src = root().join("src");
    let mut files: Vec<PathBuf> = Vec::new();
    sources(&src, &mut files);
    files.sort();
    let mut missing = Vec::new();
    for f in files {
        let rel = f.strip_prefix(&src).unwrap();
        let mut parts = rel.components();
        let top = parts.next().unwrap().as_os_str().to_str().unwrap().to_string();
        let rest: PathBuf = parts.collect();
        if rest.as_os_str().is_empty() {
            if !doc.contains(&format!("`src/{top}`")) {
                missing.push(format!("src/{top}"));
            }
            continue;
        }
        let name = format!("`{}`", rest.display());
        match section(doc, &top) {
            Some(text) if text.contains(&name) => {}
            Some(_) => missing.push(format!("src/{} (in its section, as {name})", rel.display())),
            None => missing.push(format!("src/{} (no section `src/{top}/`)", rel.display())),
        }
    }
    missing
}

/// Every number quoted as "contract version N" or "contract version (N)".
fn quoted_versions(doc: &str) -> Vec<u32> {
    let lower = doc.to_lowercase().replace('\n', " ");
    let mut out = Vec::new();
    for (at, _) in lower.match_indices("contract version") {
        let rest = lower[at + "contract version".len()..].trim_start();
        let rest = rest.strip_prefix('(').unwrap_or(rest);
        let digits: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
        if let Ok(n) = digits.parse() {
            out.push(n);
        }
    }
    out
}

/// The folders of the layer picture (the first code block), top to bottom.
fn pictured_layers(doc: &str) -> Vec<String> {
    let block = doc.split("```").nth(1).unwrap_or("");
    let mut out = Vec::new();
    for word in block.split_whitespace() {
        if let Some(name) = word.strip_suffix('/')
            && !name.is_empty()
            && name
                .chars()
                .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
        {
            out.push(name.to_string());
        }
    }
    out
}

#[test]
fn architecture_names_every_file_under_src_in_its_folders_section() {
    let missing = missing_names(&architecture());
    assert!(missing.is_empty(), "ARCHITECTURE.md does not name: {missing:#?}");
}

#[test]
fn a_file_added_to_a_folder_without_a_bullet_is_reported() {
    let doc = architecture();
    let without = doc.replace("`verdict.rs`", "`the verdict`");
    let missing = missing_names(&without);
    assert_eq!(
        missing,
        vec!["src/daemon/verdict.rs (in its section, as `verdict.rs`)".to_string()]
    );
}

#[test]
fn every_contract_version_architecture_quotes_is_the_current_one() {
    let versions = quoted_versions(&architecture());
    assert!(!versions.is_empty(), "ARCHITECTURE.md quotes no contract version");
    for v in versions {
        assert_eq!(
            v,
            servoloop::contract::CONTRACT_VERSION,
            "ARCHITECTURE.md quotes contract version {v}"
        );
    }
    assert_eq!(
        quoted_versions("the contract version (9). A contract version 12"),
        vec![9, 12]
    );
}

#[test]
fn the_layer_picture_lists_the_layers_in_the_order_the_layer_test_checks() {
    assert_eq!(pictured_layers(&architecture()), LAYERS);
}
