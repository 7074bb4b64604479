//! Collision meshes read from their files: STL (binary and ASCII), Wavefront OBJ and
//! Collada (`super::mesh_dae`), each within [`MAX_MESH_BYTES`], into triangles in the
//! mesh's own units (Collada's scaled to metres by its `<unit>`).
//!
//! Binary and ASCII STL are told apart by the one test that holds for every binary file:
//! its size is `84 + 50 n` for the `n` its header claims (a binary header may itself begin
//! with `solid`, as some exporters write). Reading streams the file; a count, an index or
//! a vertex that does not hold is an error naming the file and the place.

use crate::collision::fit::Triangle;
use nalgebra::Vector3;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};

/// The largest mesh file read (bytes): a link's collision mesh is kilobytes to a few
/// megabytes; this bounds what a hostile or mistaken file can make the loader hold.
pub const MAX_MESH_BYTES: u64 = 64 << 20;

/// Where a `<mesh filename>` points: `package://PKG/REST` in a folder `PKG` among
/// `search` (each a folder holding packages, like ROS's package path) or among the URDF's
/// own folder and its parents (a package's URDF lies inside it); `file://ABS`; else a
/// path relative to the URDF's folder. The error lists where it looked.
pub fn resolve(filename: &str, urdf_dir: &Path, search: &[PathBuf]) -> Result<PathBuf, String> {
    if let Some(abs) = filename.strip_prefix("file://") {
        let p = PathBuf::from(abs);
        return if p.is_file() {
            Ok(p)
        } else {
            Err(format!("mesh {filename:?} not found"))
        };
    }
    let Some(rest) = filename.strip_prefix("package://") else {
        let p = urdf_dir.join(filename);
        return if p.is_file() {
            Ok(p)
        } else {
            Err(format!("mesh {filename:?} not found at {}", p.display()))
        };
    };
    let (pkg, inner) = rest.split_once('/').unwrap_or((rest, ""));
    let mut tried = Vec::new();
    let ancestors = urdf_dir
        .ancestors()
        .filter(|a| a.file_name().is_some_and(|n| n == pkg));
    for root in search
        .iter()
        .map(|s| s.join(pkg))
        .chain(ancestors.map(Path::to_path_buf))
    {
        let p = root.join(inner);
        if p.is_file() {
            return Ok(p);
        }
        tried.push(p.display().to_string());
    }
    Err(format!(
        "mesh {filename:?} not found (package {pkg:?}: tried {}; give --mesh-path with the folder that holds {pkg:?})",
        if tried.is_empty() {
            "nowhere".to_string()
        } else {
            tried.join(", ")
        }
    ))
}

/// The triangles of the mesh file at `path` (STL or OBJ, by its extension), in its own
/// units. The error says what is wrong; the caller names the file.
pub fn read(path: &Path) -> Result<Vec<Triangle>, String> {
    let size = std::fs::metadata(path).map_err(|e| e.to_string())?.len();
    if size > MAX_MESH_BYTES {
        return Err(format!(
            "{size} bytes, over the {MAX_MESH_BYTES}-byte limit for a collision mesh"
        ));
    }
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    let file = std::fs::File::open(path).map_err(|e| e.to_string())?;
    let tris = match ext.as_str() {
        "stl" => stl(file, size)?,
        "obj" => obj(file)?,
        "dae" => super::mesh_dae::read(BufReader::new(file))?,
        other => {
            return Err(format!(
                "mesh format {other:?} is not read (STL, OBJ and Collada are): describe the link in [[collision.bodies]]"
            ));
        }
    };
    if tris.is_empty() {
        return Err("the mesh has no triangles".into());
    }
    Ok(tris)
}

fn finite(t: &Triangle, what: impl Fn() -> String) -> Result<(), String> {
    if t.iter().all(|v| v.iter().all(|x| x.is_finite())) {
        Ok(())
    } else {
        Err(format!("{}: a vertex is not finite: {t:?}", what()))
    }
}

/// STL, binary when the size is what the header's count says, else ASCII.
fn stl(file: std::fs::File, size: u64) -> Result<Vec<Triangle>, String> {
    let mut r = BufReader::new(file);
    let mut head = [0u8; 84];
    let got = read_up_to(&mut r, &mut head)?;
    let claimed = (got == 84).then(|| u32::from_le_bytes([head[80], head[81], head[82], head[83]]) as u64);
    if let Some(n) = claimed.filter(|n| 84 + 50 * n == size) {
        let mut out = Vec::with_capacity(n as usize);
        let mut rec = [0u8; 50];
        for i in 0..n {
            r.read_exact(&mut rec).map_err(|e| format!("triangle {i}: {e}"))?;
            let f = |o: usize| f32::from_le_bytes([rec[o], rec[o + 1], rec[o + 2], rec[o + 3]]) as f64;
            let v = |o: usize| Vector3::new(f(o), f(o + 4), f(o + 8));
            let t = [v(12), v(24), v(36)];
            finite(&t, || format!("triangle {i}"))?;
            out.push(t);
        }
        return Ok(out);
    }
    let text_start = head[..got].iter().skip_while(|b| b.is_ascii_whitespace());
    if !text_start.take(5).eq(b"solid".iter()) {
        return Err(match claimed {
            Some(n) => format!(
                "binary STL: the header claims {n} triangles ({} bytes) but the file has {size}",
                84 + 50 * n
            ),
            None => format!("{size} bytes: too short for a binary STL and not an ASCII one"),
        });
    }
    ascii_stl(head[..got].chain(r))
}

/// `read` until `buf` is full or the file ends; how many bytes came.
fn read_up_to(r: &mut impl Read, buf: &mut [u8]) -> Result<usize, String> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(k) => got += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e.to_string()),
        }
    }
    Ok(got)
}

/// ASCII STL: `facet ... outer loop vertex x y z (x3) endloop endfacet`, line by line.
fn ascii_stl(r: impl Read) -> Result<Vec<Triangle>, String> {
    let mut out = Vec::new();
    let mut loop_vertices: Option<Vec<Vector3<f64>>> = None;
    for (no, line) in BufReader::new(r).lines().enumerate() {
        let line = line.map_err(|e| format!("line {}: {e}", no + 1))?;
        let mut words = line.split_ascii_whitespace();
        let at = || format!("line {}", no + 1);
        match words.next() {
            Some("outer") => loop_vertices = Some(Vec::with_capacity(3)),
            Some("vertex") => {
                let Some(v) = loop_vertices.as_mut() else {
                    return Err(format!("{}: a vertex outside an `outer loop`", at()));
                };
                let xyz: Vec<f64> = words
                    .map(str::parse)
                    .collect::<Result<_, _>>()
                    .map_err(|e| format!("{}: {e}", at()))?;
                if xyz.len() != 3 || v.len() == 3 {
                    return Err(format!(
                        "{}: a loop has three vertices of three numbers each",
                        at()
                    ));
                }
                v.push(Vector3::new(xyz[0], xyz[1], xyz[2]));
            }
            Some("endloop") => {
                let v = loop_vertices.take().unwrap_or_default();
                let t: Triangle = v
                    .try_into()
                    .map_err(|v: Vec<_>| format!("{}: a loop of {} vertices", at(), v.len()))?;
                finite(&t, at)?;
                out.push(t);
            }
            _ => {}
        }
    }
    if loop_vertices.is_some() {
        return Err("the file ends inside a loop".into());
    }
    Ok(out)
}

/// Wavefront OBJ by tobj (its faces triangulated; materials are not read).
fn obj(file: std::fs::File) -> Result<Vec<Triangle>, String> {
    let options = tobj::LoadOptions {
        triangulate: true,
        single_index: true,
        ..Default::default()
    };
    let (models, _) = tobj::load_obj_buf(&mut BufReader::new(file), &options, |_| {
        Ok((Vec::new(), Default::default()))
    })
    .map_err(|e| format!("OBJ: {e}"))?;
    let mut out = Vec::new();
    for m in &models {
        let p = &m.mesh.positions;
        let vertex = |i: u32| -> Result<Vector3<f64>, String> {
            let k = 3 * i as usize;
            p.get(k..k + 3)
                .map(|c| Vector3::new(c[0] as f64, c[1] as f64, c[2] as f64))
                .ok_or_else(|| format!("OBJ {:?}: a face refers to vertex {i} of {}", m.name, p.len() / 3))
        };
        for (f, idx) in m.mesh.indices.chunks_exact(3).enumerate() {
            let t = [vertex(idx[0])?, vertex(idx[1])?, vertex(idx[2])?];
            finite(&t, || format!("OBJ {:?}: face {f}", m.name))?;
            out.push(t);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn file(name: &str, bytes: &[u8]) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("servoloop-mesh-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(name);
        std::fs::File::create(&p).unwrap().write_all(bytes).unwrap();
        p
    }

    fn binary_stl(header: &[u8], tris: &[[[f32; 3]; 3]], claimed: Option<u32>) -> Vec<u8> {
        let mut b = vec![0u8; 80];
        b[..header.len()].copy_from_slice(header);
        b.extend(claimed.unwrap_or(tris.len() as u32).to_le_bytes());
        for t in tris {
            b.extend([0u8; 12]);
            for v in t {
                for x in v {
                    b.extend(x.to_le_bytes());
                }
            }
            b.extend([0u8; 2]);
        }
        b
    }

    const TRI: [[f32; 3]; 3] = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.5]];

    #[test]
    fn a_binary_stl_is_read_even_when_its_header_begins_with_solid() {
        let p = file(
            "solid.stl",
            &binary_stl(b"solid exported by a CAD tool", &[TRI, TRI], None),
        );
        let t = read(&p).unwrap();
        assert_eq!(t.len(), 2);
        assert_eq!(t[1][2], Vector3::new(0.0, 1.0, 0.5));
    }

    #[test]
    fn an_ascii_stl_is_read_by_its_loops() {
        let text = "solid x\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 1 0 0\n   vertex 0 1 0.5\n  endloop\n endfacet\nendsolid x\n";
        let t = read(&file("a.stl", text.as_bytes())).unwrap();
        assert_eq!(
            t,
            vec![[Vector3::zeros(), Vector3::x(), Vector3::new(0.0, 1.0, 0.5)]]
        );
    }

    #[test]
    fn truncated_overclaimed_and_nan_stls_are_errors_that_say_why() {
        let mut cut = binary_stl(b"", &[TRI, TRI], None);
        cut.truncate(cut.len() - 7);
        let e = read(&file("cut.stl", &cut)).unwrap_err();
        assert!(
            e.contains("claims 2 triangles (184 bytes) but the file has 177"),
            "{e}"
        );
        // A header claiming 2^31 triangles (a 100 GB file) for a file of one: refused by
        // the size, nothing allocated for the claim.
        let e = read(&file("bomb.stl", &binary_stl(b"", &[TRI], Some(1 << 31)))).unwrap_err();
        assert!(e.contains("claims 2147483648 triangles"), "{e}");
        let mut nan = TRI;
        nan[1][2] = f32::NAN;
        let e = read(&file("nan.stl", &binary_stl(b"", &[TRI, nan], None))).unwrap_err();
        assert!(e.contains("triangle 1: a vertex is not finite"), "{e}");
        let e = read(&file("short.stl", b"abc")).unwrap_err();
        assert!(e.contains("too short"), "{e}");
        let e = read(&file("empty.stl", &binary_stl(b"", &[], None))).unwrap_err();
        assert!(e.contains("no triangles"), "{e}");
        let bad = "solid x\n outer loop\n vertex 0 0 0\n vertex 1 0 nan\n vertex 0 1 0\n endloop\n";
        assert!(
            read(&file("nan_ascii.stl", bad.as_bytes()))
                .unwrap_err()
                .contains("not finite")
        );
        let four =
            "solid x\n outer loop\n vertex 0 0 0\n vertex 1 0 0\n vertex 0 1 0\n vertex 1 1 1\n endloop\n";
        assert!(
            read(&file("four.stl", four.as_bytes()))
                .unwrap_err()
                .contains("three vertices")
        );
    }

    #[test]
    fn a_file_over_the_limit_is_refused_by_its_size_before_it_is_read() {
        let p = file("big.stl", b"");
        std::fs::File::options()
            .write(true)
            .open(&p)
            .unwrap()
            .set_len(MAX_MESH_BYTES + 1)
            .unwrap();
        let e = read(&p).unwrap_err();
        assert!(e.contains("over the"), "{e}");
    }

    #[test]
    fn an_obj_is_triangulated_and_a_bad_index_is_an_error() {
        let text = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n";
        let t = read(&file("quad.obj", text.as_bytes())).unwrap();
        assert_eq!(t.len(), 2);
        assert!(read(&file("bad.obj", b"v 0 0 0\nv 1 0 0\nf 1 2 9\n")).is_err());
        assert!(
            read(&file("nan.obj", b"v 0 0 nan\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"))
                .unwrap_err()
                .contains("not finite")
        );
    }

    #[test]
    fn package_paths_resolve_in_the_search_folders_then_above_the_urdf() {
        let root = std::env::temp_dir().join(format!("servoloop-pkg-{}", std::process::id()));
        let mesh = root.join("my_robot/meshes/link1.stl");
        std::fs::create_dir_all(mesh.parent().unwrap()).unwrap();
        std::fs::write(&mesh, b"").unwrap();
        std::fs::create_dir_all(root.join("my_robot/urdf")).unwrap();
        let urdf_dir = root.join("my_robot/urdf");
        let name = "package://my_robot/meshes/link1.stl";
        assert_eq!(resolve(name, &urdf_dir, &[]).unwrap(), mesh);
        assert_eq!(
            resolve(name, Path::new("/nowhere"), std::slice::from_ref(&root)).unwrap(),
            mesh
        );
        assert_eq!(
            resolve("../meshes/link1.stl", &urdf_dir, &[]).unwrap(),
            urdf_dir.join("../meshes/link1.stl")
        );
        let e = resolve("package://other/x.stl", &urdf_dir, std::slice::from_ref(&root)).unwrap_err();
        assert!(e.contains("--mesh-path") && e.contains("other"), "{e}");
    }
}
