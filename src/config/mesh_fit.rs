//! Links whose URDF `<collision>` is only meshes get capsules fitted at load
//! ([`crate::collision::fit`]), written into the raw configuration as
//! `[[collision.bodies]]`: a recording then holds the fitted bodies and replays without
//! the mesh files, and `collision --fit` prints the same TOML a user may keep.

use super::ConfigError;
use super::mesh;
use super::raw::{RawBody, RawCapsule, RawCollision, RawConfig};
use super::urdf::{UrdfChain, UrdfGeometry};
use crate::collision::SweptSphere;
use crate::collision::fit::{self, Triangle};
use nalgebra::{Point3, Vector3};
use std::path::{Path, PathBuf};

/// Reads a mesh file's triangles (the file on disk at load, none for a recording).
pub(super) type ReadMesh<'a> = &'a dyn Fn(&Path) -> Result<Vec<Triangle>, String>;

/// Fits every mesh-only link of `chain` that `[[collision.bodies]]` leaves alone.
/// `urdf_file` names the URDF in errors; `search`: the `--mesh-path` and `robot.mesh_path`
/// folders. A mesh that cannot be found or read is an error naming it: a link without
/// its body would be blind to every obstacle.
pub(super) fn fit_mesh_links(
    raw: &mut RawConfig,
    chain: &UrdfChain,
    urdf_file: &Path,
    search: &[PathBuf],
    read_mesh: ReadMesh,
) -> Result<(), ConfigError> {
    let urdf_dir = urdf_file.parent().unwrap_or(Path::new(""));
    let kept = |name: &str| {
        raw.collision
            .as_ref()
            .is_some_and(|c| c.bodies.iter().any(|b| b.link == name))
    };
    let to_fit: Vec<_> = chain
        .links
        .iter()
        .filter(|link| {
            !link.collisions.is_empty()
                && link
                    .collisions
                    .iter()
                    .all(|(_, g)| matches!(g, UrdfGeometry::Mesh { .. }))
                && !kept(&link.name)
        })
        .collect();
    if to_fit.is_empty() {
        // No `[collision]` section is added where there is nothing to fit.
        return Ok(());
    }
    let collision = raw.collision.get_or_insert_with(RawCollision::default);
    for link in to_fit {
        let key = format!("link {:?} <collision> <mesh>", link.name);
        let mut triangles = Vec::new();
        let mut files = Vec::new();
        for (origin, g) in &link.collisions {
            let UrdfGeometry::Mesh { filename, scale } = g else {
                continue;
            };
            let err = |file: String, reason: String| ConfigError {
                file,
                key: key.clone(),
                reason,
            };
            if !scale.iter().all(|s| s.is_finite() && *s != 0.0) {
                return Err(err(
                    urdf_file.display().to_string(),
                    format!("scale must be finite and non-zero, got {scale:?}"),
                ));
            }
            let path = mesh::resolve(filename, urdf_dir, search)
                .map_err(|reason| err(urdf_file.display().to_string(), reason))?;
            let tris = read_mesh(&path).map_err(|reason| err(path.display().to_string(), reason))?;
            let s = Vector3::from(*scale);
            let place = |v: &Vector3<f64>| (origin * Point3::from(v.component_mul(&s))).coords;
            triangles.extend(tris.iter().map(|t| [place(&t[0]), place(&t[1]), place(&t[2])]));
            files.push(
                path.file_name()
                    .map_or(filename.clone(), |n| n.to_string_lossy().into_owned()),
            );
        }
        let fitted = fit::fit(&triangles).ok_or_else(|| ConfigError {
            file: urdf_file.display().to_string(),
            key: key.clone(),
            reason: "the mesh has no triangle to fit".into(),
        })?;
        let (mean, worst) = crate::collision::excess::excess(&fitted.capsules, &triangles);
        let note = format!(
            "fitted to {} ({} triangles): {} capsule{}, excess over the mesh mean {:.1} mm, worst {:.1} mm",
            files.join(", "),
            triangles.len(),
            fitted.capsules.len(),
            if fitted.capsules.len() == 1 { "" } else { "s" },
            mean * 1e3,
            worst * 1e3
        );
        for c in &fitted.capsules {
            collision.bodies.push(RawBody {
                link: link.name.clone(),
                capsule: Some(RawCapsule {
                    a: c.a.into(),
                    b: c.b.into(),
                    radius: c.radius,
                }),
                sphere: None,
                fitted: Some(note.clone()),
            });
        }
    }
    Ok(())
}

/// A fitted body as `collision --fit` prints it.
pub struct FittedBody {
    pub link: String,
    /// In the link's frame (m).
    pub capsule: SweptSphere,
    /// The link's fit (`BodyModel::fit_notes`).
    pub note: String,
}

/// The fitted bodies as `[[collision.bodies]]` TOML, a comment with each link's fit.
pub fn bodies_toml(bodies: &[FittedBody]) -> String {
    let mut out = String::new();
    let mut last = "";
    for FittedBody { link, capsule, note } in bodies {
        let (a, b, r) = (&capsule.a, &capsule.b, capsule.radius);
        if link != last {
            out.push_str(&format!("\n# {link}: {note}\n"));
            last = link;
        }
        let v = |p: &Vector3<f64>| format!("[{:.6}, {:.6}, {:.6}]", p[0], p[1], p[2]);
        // Six decimals round a point by up to 0.5 um: the radius is rounded up by 1 um so
        // the printed capsule still holds every vertex.
        let r = (r * 1e6 + 1.0).ceil() / 1e6;
        out.push_str(&format!(
            "[[collision.bodies]]\nlink = {link:?}\ncapsule = {{ a = {}, b = {}, radius = {r:.6} }}\nfitted = {note:?}\n",
            v(a),
            v(b)
        ));
    }
    out
}
