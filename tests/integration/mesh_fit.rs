//! A URDF whose links have only mesh `<collision>` geometry gets a body through the real
//! binary: fitted at load with the default options (`check` reports it), printed by
//! `collision --fit` as TOML that loads back to the same bodies, and a missing or broken
//! mesh exits 2 naming the file.

use crate::common::servoloop;
use std::path::{Path, PathBuf};

/// A closed box mesh of half-sizes `h` centred at `c`, as binary STL.
fn box_stl(h: [f32; 3], c: [f32; 3]) -> Vec<u8> {
    let corner = |i: usize| [0, 1, 2].map(|k| c[k] + if i >> k & 1 == 0 { -h[k] } else { h[k] });
    let faces = [
        [0, 1, 3, 2],
        [4, 6, 7, 5],
        [0, 4, 5, 1],
        [2, 3, 7, 6],
        [0, 2, 6, 4],
        [1, 5, 7, 3],
    ];
    let mut b = vec![0u8; 80];
    b.extend(12u32.to_le_bytes());
    for f in faces {
        for t in [[f[0], f[1], f[2]], [f[0], f[2], f[3]]] {
            b.extend([0u8; 12]);
            for v in t {
                for x in corner(v) {
                    b.extend(x.to_le_bytes());
                }
            }
            b.extend([0u8; 2]);
        }
    }
    b
}

/// A package `arm_description` in a fresh folder: a two-joint URDF whose links `l1` and
/// `l2` have only `package://` mesh collision (l2's scaled by 0.001 from millimetres and
/// placed 0.05 m up), and the meshes. Returns (the folder holding the package, the URDF).
fn package(tag: &str) -> (PathBuf, PathBuf) {
    let root = std::env::temp_dir().join(format!("servoloop-meshfit-{tag}-{}", std::process::id()));
    let pkg = root.join("arm_description");
    std::fs::create_dir_all(pkg.join("meshes")).unwrap();
    std::fs::create_dir_all(pkg.join("urdf")).unwrap();
    std::fs::write(
        pkg.join("meshes/l1.stl"),
        box_stl([0.03, 0.03, 0.15], [0.0, 0.0, 0.15]),
    )
    .unwrap();
    std::fs::write(
        pkg.join("meshes/l2.stl"),
        box_stl([25.0, 25.0, 100.0], [0.0, 0.0, 100.0]),
    )
    .unwrap();
    let mesh = |name: &str, extra: &str| {
        format!(
            "<collision>{extra}<geometry><mesh filename=\"package://arm_description/meshes/{name}\"{}/></geometry></collision>",
            if name == "l2.stl" {
                " scale=\"0.001 0.001 0.001\""
            } else {
                ""
            }
        )
    };
    let urdf = format!(
        r#"<robot name="meshy">
<link name="base"/>
<link name="l1">{}</link>
<link name="l2">{}</link>
<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0 0 0.1"/><axis xyz="0 0 1"/><limit lower="-2" upper="2" velocity="1" effort="1"/></joint>
<joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.3"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" velocity="1" effort="1"/></joint>
</robot>"#,
        mesh("l1.stl", ""),
        mesh("l2.stl", "<origin xyz=\"0 0 0.05\"/>")
    );
    let path = pkg.join("urdf/meshy.urdf");
    std::fs::write(&path, urdf).unwrap();
    (root, path)
}

fn run(args: &[&str]) -> (Option<i32>, String, String) {
    let out = servoloop().args(args).output().unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn bodies(json: &str) -> Vec<serde_json::Value> {
    let v: serde_json::Value = serde_json::from_str(json).unwrap();
    v["collision"]["bodies"].as_array().unwrap().clone()
}

fn dist(p: &[f64; 3], a: &[f64; 3], b: &[f64; 3]) -> f64 {
    let d: Vec<f64> = (0..3).map(|k| b[k] - a[k]).collect();
    let len2: f64 = d.iter().map(|x| x * x).sum();
    let t = if len2 > 0.0 {
        ((0..3).map(|k| (p[k] - a[k]) * d[k]).sum::<f64>() / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (0..3)
        .map(|k| (p[k] - a[k] - t * d[k]).powi(2))
        .sum::<f64>()
        .sqrt()
}

fn point(v: &serde_json::Value) -> [f64; 3] {
    [0, 1, 2].map(|k| v[k].as_f64().unwrap())
}

#[test]
fn mesh_only_links_are_fitted_at_load_and_hold_every_corner_of_their_mesh() {
    let (_root, urdf) = package("load");
    let u = urdf.to_str().unwrap();
    let (code, text, err) = run(&["--urdf", u, "check"]);
    assert_eq!(code, Some(0), "{err}");
    assert!(
        text.contains("l1 (fitted to the URDF's <collision> meshes)"),
        "{text}"
    );
    assert!(
        text.contains("fitted to l2.stl (12 triangles): 1 capsule"),
        "{text}"
    );
    let (code, json, err) = run(&["--urdf", u, "check", "--json"]);
    assert_eq!(code, Some(0), "{err}");
    let b = bodies(&json);
    // Every corner of each box, as the STL holds it (f32) and in the link's frame (l2's
    // scaled from millimetres and lifted 0.05 m by its <collision> origin), is inside its
    // link's capsule.
    let boxes = [
        ("l1", [0.03f32, 0.03, 0.15], [0.0f32, 0.0, 0.15], 1.0, 0.0),
        ("l2", [25.0, 25.0, 100.0], [0.0, 0.0, 100.0], 0.001, 0.05),
    ];
    for (link, h32, c32, scale, lift) in boxes {
        let h = h32.map(|x| x as f64 * scale);
        let caps: Vec<&serde_json::Value> = b.iter().filter(|x| x["link"] == link).collect();
        assert_eq!(caps.len(), 1, "{link}: {json}");
        let (a, bb, r) = (
            point(&caps[0]["a"]),
            point(&caps[0]["b"]),
            caps[0]["radius"].as_f64().unwrap(),
        );
        for i in 0..8 {
            let p = [0, 1, 2].map(|k| {
                let v = c32[k] + if i >> k & 1 == 0 { -h32[k] } else { h32[k] };
                v as f64 * scale + if k == 2 { lift } else { 0.0 }
            });
            assert!(
                dist(&p, &a, &bb) <= r,
                "{link} corner {p:?} outside {a:?} {bb:?} {r}"
            );
        }
        // Tight: the cross-section's corners set the radius (half-diagonal), within 5%.
        let half_diagonal = (h[0] * h[0] + h[1] * h[1]).sqrt();
        assert!(r < 1.05 * half_diagonal, "{link}: radius {r} vs {half_diagonal}");
    }
}

#[test]
fn the_fit_printed_by_collision_fit_loads_back_to_the_same_bodies_without_the_meshes() {
    let (root, urdf) = package("print");
    let u = urdf.to_str().unwrap();
    let (code, toml, err) = run(&["--urdf", u, "collision", "--fit"]);
    assert_eq!(code, Some(0), "{err}");
    assert_eq!(toml.matches("[[collision.bodies]]").count(), 2, "{toml}");
    let defaults =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("config/urdf_defaults.toml"))
            .unwrap();
    let config = root.join("kept.toml");
    let robot = format!("[robot]\nurdf = {:?}\n", u);
    std::fs::write(&config, defaults.replacen("[robot]\n", &robot, 1) + &toml).unwrap();
    // The meshes gone: the kept bodies need none.
    std::fs::remove_dir_all(root.join("arm_description/meshes")).unwrap();
    let (code, json, err) = run(&["--config", config.to_str().unwrap(), "check", "--json"]);
    assert_eq!(code, Some(0), "{err}");
    let (_r2, urdf2) = package("print-again");
    let (_, fresh, _) = run(&["--urdf", urdf2.to_str().unwrap(), "check", "--json"]);
    for (kept, fitted) in bodies(&json).iter().zip(bodies(&fresh).iter()) {
        assert_eq!(kept["link"], fitted["link"]);
        assert_eq!(kept["source"], fitted["source"]);
        // Printed to 1 um, the radius rounded up by 1 um so the capsule still holds.
        for k in ["a", "b"] {
            for i in 0..3 {
                assert!((kept[k][i].as_f64().unwrap() - fitted[k][i].as_f64().unwrap()).abs() <= 5e-7);
            }
        }
        let (rk, rf) = (
            kept["radius"].as_f64().unwrap(),
            fitted["radius"].as_f64().unwrap(),
        );
        assert!(rk >= rf + 1e-6 - 1e-12 && rk <= rf + 2e-6 + 1e-12, "{rk} vs {rf}");
    }
}

#[test]
fn a_missing_or_broken_mesh_exits_2_naming_the_file() {
    let (root, urdf) = package("broken");
    let u = urdf.to_str().unwrap();
    let l1 = root.join("arm_description/meshes/l1.stl");
    let mut cut = std::fs::read(&l1).unwrap();
    cut.truncate(cut.len() - 10);
    std::fs::write(&l1, &cut).unwrap();
    let (code, _, err) = run(&["--urdf", u, "check"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("l1.stl") && err.contains("claims 12 triangles"),
        "{err}"
    );
    assert!(err.contains("link \"l1\" <collision> <mesh>"), "{err}");
    std::fs::remove_file(&l1).unwrap();
    let (code, _, err) = run(&["--urdf", u, "check"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("package://arm_description/meshes/l1.stl") && err.contains("--mesh-path"),
        "{err}"
    );
    // The URDF moved away from its package: found again through --mesh-path.
    std::fs::write(&l1, box_stl([0.03, 0.03, 0.15], [0.0, 0.0, 0.15])).unwrap();
    let elsewhere = std::env::temp_dir().join(format!("servoloop-meshfit-alone-{}.urdf", std::process::id()));
    std::fs::copy(&urdf, &elsewhere).unwrap();
    let (code, _, err) = run(&["--urdf", elsewhere.to_str().unwrap(), "check"]);
    assert_eq!(code, Some(2), "{err}");
    let (code, _, err) = run(&[
        "--urdf",
        elsewhere.to_str().unwrap(),
        "--mesh-path",
        root.to_str().unwrap(),
        "check",
    ]);
    assert_eq!(code, Some(0), "{err}");
}
