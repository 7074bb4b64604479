//! Collada (`.dae`) collision meshes, the subset that holds triangles: `<triangles>`,
//! `<polylist>` and `<polygons>` (fanned into triangles) over a `<vertices>` POSITION
//! source, placed by the `<visual_scene>`'s node transforms (`<matrix>`, `<translate>`,
//! `<rotate>`, `<scale>`) and scaled by `<unit meter>`. One streaming pass with
//! quick-xml (no tree, no entity expansion), the nesting within [`MAX_DEPTH`] and the
//! triangles within [`MAX_TRIANGLES`]; what it cannot place (another up axis than Z, an
//! `<instance_node>`, strips and fans) is an error, never a body that leaves part out.

use crate::collision::fit::Triangle;
use nalgebra::{Matrix4, Point3, Rotation3, Unit, Vector3};
use quick_xml::events::{BytesStart, Event};
use std::collections::HashMap;
use std::io::BufRead;

/// The deepest element nesting read (a Collada file from any exporter nests about 10).
pub const MAX_DEPTH: usize = 128;
/// The most triangles one file gives (a collision mesh has thousands).
pub const MAX_TRIANGLES: usize = 4_000_000;

#[derive(Default)]
struct Primitive {
    /// `#id` of the `<vertices>` its VERTEX input names.
    vertices: String,
    /// The VERTEX input's offset and the number of inputs per vertex.
    offset: usize,
    stride: usize,
    /// Vertices per polygon (`<polylist>`'s `<vcount>`); empty for `<triangles>`.
    vcount: Vec<usize>,
    /// Index lists: one for `<triangles>` and `<polylist>`, one per polygon for `<polygons>`.
    p: Vec<Vec<usize>>,
    polygons: bool,
}

#[derive(Default)]
struct Doc {
    meter: f64,
    up: String,
    sources: HashMap<String, Vec<f64>>,
    /// `<vertices id>` -> its POSITION source's id.
    vertices: HashMap<String, String>,
    geometries: HashMap<String, Vec<Primitive>>,
    /// `<instance_geometry url>` with the node transform it sits under.
    instances: Vec<(String, Matrix4<f64>)>,
}

fn attr(e: &BytesStart, name: &[u8]) -> Option<String> {
    e.attributes()
        .with_checks(false)
        .flatten()
        .find(|a| a.key.as_ref() == name)
        .and_then(|a| a.unescape_value().ok().map(|v| v.into_owned()))
}

fn numbers<T: std::str::FromStr>(text: &str, what: &str) -> Result<Vec<T>, String> {
    text.split_ascii_whitespace()
        .map(|w| w.parse().map_err(|_| format!("<{what}>: {w:?} is not a number")))
        .collect()
}

/// The triangles of a Collada document, in metres.
pub fn read(input: impl BufRead) -> Result<Vec<Triangle>, String> {
    let doc = parse(input)?;
    if !doc.up.is_empty() && doc.up != "Z_UP" {
        return Err(format!(
            "<up_axis> {} is not read (Z_UP is): describe the link in [[collision.bodies]]",
            doc.up
        ));
    }
    let placed: Vec<(String, Matrix4<f64>)> = if doc.instances.is_empty() {
        doc.geometries
            .keys()
            .map(|k| (k.clone(), Matrix4::identity()))
            .collect()
    } else {
        doc.instances.clone()
    };
    let scale = if doc.meter > 0.0 { doc.meter } else { 1.0 };
    let mut out = Vec::new();
    for (id, m) in &placed {
        let id = id.trim_start_matches('#');
        let prims = doc
            .geometries
            .get(id)
            .ok_or_else(|| format!("<instance_geometry url=\"#{id}\">: no such <geometry>"))?;
        for prim in prims {
            triangles_of(&doc, prim, &(Matrix4::new_scaling(scale) * m), &mut out)?;
        }
    }
    Ok(out)
}

fn triangles_of(
    doc: &Doc,
    prim: &Primitive,
    m: &Matrix4<f64>,
    out: &mut Vec<Triangle>,
) -> Result<(), String> {
    let vid = prim.vertices.trim_start_matches('#');
    let pos_id = doc
        .vertices
        .get(vid)
        .ok_or_else(|| format!("<input semantic=\"VERTEX\" source=\"#{vid}\">: no such <vertices>"))?;
    let pos = doc
        .sources
        .get(pos_id.trim_start_matches('#'))
        .ok_or_else(|| format!("<vertices id=\"{vid}\">: no <float_array> source {pos_id:?}"))?;
    let vertex = |i: usize| -> Result<Vector3<f64>, String> {
        let c = pos
            .get(3 * i..3 * i + 3)
            .ok_or_else(|| format!("<p> refers to vertex {i} of {}", pos.len() / 3))?;
        Ok(m.transform_point(&Point3::new(c[0], c[1], c[2])).coords)
    };
    let stride = prim.stride.max(1);
    let mut polygon = |p: &[usize], corners: usize, at: usize| -> Result<(), String> {
        let idx = |k: usize| -> Result<usize, String> {
            p.get((at + k) * stride + prim.offset)
                .copied()
                .ok_or_else(|| "<p> ends inside a polygon".to_string())
        };
        let first = vertex(idx(0)?)?;
        for k in 1..corners.saturating_sub(1) {
            if out.len() >= MAX_TRIANGLES {
                return Err(format!("more than {MAX_TRIANGLES} triangles"));
            }
            out.push([first, vertex(idx(k)?)?, vertex(idx(k + 1)?)?]);
        }
        Ok(())
    };
    if prim.polygons {
        for p in &prim.p {
            polygon(p, p.len() / stride, 0)?;
        }
    } else if let Some(p) = prim.p.first() {
        if prim.vcount.is_empty() {
            for t in 0..p.len() / (3 * stride) {
                polygon(p, 3, 3 * t)?;
            }
        } else {
            let mut at = 0;
            for &n in &prim.vcount {
                polygon(p, n, at)?;
                at += n;
            }
        }
    }
    Ok(())
}

/// A node transform element (`<matrix>`, `<translate>`, `<rotate>`, `<scale>`).
fn transform(tag: &[u8], v: &[f64]) -> Result<Matrix4<f64>, String> {
    let need = |n: usize, name: &str| {
        if v.len() == n {
            Ok(())
        } else {
            Err(format!("<{name}> has {} numbers, not {n}", v.len()))
        }
    };
    Ok(match tag {
        b"matrix" => {
            need(16, "matrix")?;
            Matrix4::from_row_slice(v)
        }
        b"translate" => {
            need(3, "translate")?;
            Matrix4::new_translation(&Vector3::new(v[0], v[1], v[2]))
        }
        b"scale" => {
            need(3, "scale")?;
            Matrix4::new_nonuniform_scaling(&Vector3::new(v[0], v[1], v[2]))
        }
        _ => {
            need(4, "rotate")?;
            let axis = Unit::try_new(Vector3::new(v[0], v[1], v[2]), 1e-12)
                .ok_or_else(|| "<rotate> has a zero axis".to_string())?;
            Rotation3::from_axis_angle(&axis, v[3].to_radians()).to_homogeneous()
        }
    })
}

/// What the pass keeps while it reads.
#[derive(Default)]
struct State {
    doc: Doc,
    /// Open elements' local names.
    stack: Vec<Vec<u8>>,
    /// The node transforms: one per open `<node>`, each its parent's times its own.
    nodes: Vec<Matrix4<f64>>,
    geometry: String,
    source: String,
    /// The accessor stride of each source (absent: 3).
    strides: HashMap<String, usize>,
    vertices_id: String,
    prim: Option<Primitive>,
    text: String,
}

impl State {
    fn open(&mut self, e: &BytesStart) -> Result<(), String> {
        let name = e.local_name().as_ref().to_vec();
        let get = |k: &[u8]| attr(e, k).unwrap_or_default();
        match name.as_slice() {
            b"unit" => self.doc.meter = get(b"meter").parse().unwrap_or(1.0),
            b"geometry" => self.geometry = get(b"id"),
            b"source" => self.source = get(b"id"),
            b"accessor" => {
                let stride = get(b"stride").parse().unwrap_or(1);
                self.strides.insert(self.source.clone(), stride);
            }
            b"vertices" => self.vertices_id = get(b"id"),
            b"input" => {
                let (semantic, src) = (get(b"semantic"), get(b"source"));
                let offset: usize = get(b"offset").parse().unwrap_or(0);
                if let Some(p) = self.prim.as_mut() {
                    p.stride = p.stride.max(offset + 1);
                    if semantic == "VERTEX" {
                        p.vertices = src;
                        p.offset = offset;
                    }
                } else if !self.vertices_id.is_empty() && semantic == "POSITION" {
                    let id = src.trim_start_matches('#').to_string();
                    if self.strides.get(&id).is_some_and(|&k| k != 3) {
                        return Err(format!("source {id:?}: positions with a stride other than 3"));
                    }
                    self.doc.vertices.insert(self.vertices_id.clone(), id);
                }
            }
            b"triangles" | b"polylist" | b"polygons" => {
                self.prim = Some(Primitive {
                    polygons: name == b"polygons",
                    ..Primitive::default()
                })
            }
            b"tristrips" | b"trifans" | b"instance_node" => {
                return Err(format!(
                    "<{}> is not read: describe the link in [[collision.bodies]]",
                    String::from_utf8_lossy(&name)
                ));
            }
            b"node" => self
                .nodes
                .push(self.nodes.last().copied().unwrap_or_else(Matrix4::identity)),
            b"instance_geometry" => {
                let at = self.nodes.last().copied().unwrap_or_else(Matrix4::identity);
                self.doc.instances.push((get(b"url"), at));
            }
            _ => {}
        }
        self.text.clear();
        self.stack.push(name);
        if self.stack.len() > MAX_DEPTH {
            return Err(format!("nested deeper than {MAX_DEPTH} elements"));
        }
        Ok(())
    }

    fn close(&mut self) -> Result<(), String> {
        let name = self.stack.pop().unwrap_or_default();
        let parent_is_node = self.stack.last().is_some_and(|p| p == b"node");
        let text = std::mem::take(&mut self.text);
        match name.as_slice() {
            b"float_array" => {
                let v = numbers(&text, "float_array")?;
                if !v.iter().all(|x: &f64| x.is_finite()) {
                    return Err(format!(
                        "<float_array> of source {:?}: a number is not finite",
                        self.source
                    ));
                }
                self.doc.sources.insert(self.source.clone(), v);
            }
            b"p" => {
                if let Some(p) = self.prim.as_mut() {
                    p.p.push(numbers(&text, "p")?);
                }
            }
            b"vcount" => {
                if let Some(p) = self.prim.as_mut() {
                    p.vcount = numbers(&text, "vcount")?;
                }
            }
            b"triangles" | b"polylist" | b"polygons" => {
                if let Some(p) = self.prim.take() {
                    self.doc
                        .geometries
                        .entry(self.geometry.clone())
                        .or_default()
                        .push(p);
                }
            }
            b"vertices" => self.vertices_id.clear(),
            b"source" => self.source.clear(),
            b"node" => {
                self.nodes.pop();
            }
            b"up_axis" => self.doc.up = text.trim().to_string(),
            b"matrix" | b"translate" | b"rotate" | b"scale" if parent_is_node => {
                let m = transform(&name, &numbers(&text, "transform")?)?;
                if let Some(t) = self.nodes.last_mut() {
                    *t *= m;
                }
            }
            _ => {}
        }
        Ok(())
    }
}

fn parse(input: impl BufRead) -> Result<Doc, String> {
    let mut reader = quick_xml::Reader::from_reader(input);
    let mut buf = Vec::new();
    let mut st = State::default();
    loop {
        let at = reader.buffer_position();
        let event = reader
            .read_event_into(&mut buf)
            .map_err(|e| format!("malformed XML at byte {at}: {e}"))?;
        match event {
            Event::Start(e) => st.open(&e)?,
            Event::Empty(e) => {
                st.open(&e)?;
                st.close()?;
            }
            Event::End(_) => st.close()?,
            Event::Text(t) => st
                .text
                .push_str(&t.decode().map_err(|e| format!("byte {at}: {e}"))?),
            Event::Eof => break,
            _ => {}
        }
        buf.clear();
    }
    if st.doc.geometries.is_empty() {
        return Err("no <triangles>, <polylist> or <polygons> in any <geometry>".into());
    }
    Ok(st.doc)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dae(body: &str, scene: &str) -> String {
        format!(
            r##"<?xml version="1.0"?><COLLADA><asset><unit meter="0.001"/><up_axis>Z_UP</up_axis></asset>
<library_geometries><geometry id="g"><mesh>
<source id="pos"><float_array id="pa" count="12">0 0 0 1000 0 0 0 1000 0 0 0 1000</float_array>
<technique_common><accessor source="#pa" count="4" stride="3"/></technique_common></source>
<vertices id="v"><input semantic="POSITION" source="#pos"/></vertices>
{body}
</mesh></geometry></library_geometries>{scene}</COLLADA>"##
        )
    }

    #[test]
    fn triangles_and_polylists_are_read_in_metres_under_their_node_transform() {
        let tri = r##"<triangles count="1"><input semantic="VERTEX" source="#v" offset="0"/><input semantic="NORMAL" source="#n" offset="1"/><p>0 0 1 0 2 0</p></triangles>"##;
        let scene = r##"<library_visual_scenes><visual_scene id="s"><node><translate>0 0 500</translate><instance_geometry url="#g"/></node></visual_scene></library_visual_scenes>"##;
        let t = read(dae(tri, scene).as_bytes()).unwrap();
        assert_eq!(t.len(), 1);
        // unit 1 mm: (1000, 0, 0) is 1 m; the node's translation 500 is 0.5 m.
        assert!(
            (t[0][1] - Vector3::new(1.0, 0.0, 0.5)).norm() < 1e-12,
            "{:?}",
            t[0]
        );
        let quad = r##"<polylist count="1"><input semantic="VERTEX" source="#v" offset="0"/><vcount>4</vcount><p>0 1 2 3</p></polylist>"##;
        assert_eq!(read(dae(quad, "").as_bytes()).unwrap().len(), 2);
    }

    #[test]
    fn what_cannot_be_placed_is_an_error_never_a_partial_mesh() {
        let tri = r##"<triangles count="1"><input semantic="VERTEX" source="#v" offset="0"/><p>0 1 9</p></triangles>"##;
        assert!(
            read(dae(tri, "").as_bytes())
                .unwrap_err()
                .contains("vertex 9 of 4")
        );
        let strip = r##"<tristrips count="1"><input semantic="VERTEX" source="#v" offset="0"/><p>0 1 2 3</p></tristrips>"##;
        assert!(read(dae(strip, "").as_bytes()).unwrap_err().contains("tristrips"));
        let y = dae("", "").replace("Z_UP", "Y_UP");
        assert!(read(y.as_bytes()).is_err());
        let deep = format!("<COLLADA>{}</COLLADA>", "<node>".repeat(10_000));
        assert!(read(deep.as_bytes()).unwrap_err().contains("nested deeper"));
        let nan = dae(r##"<triangles count="1"><input semantic="VERTEX" source="#v" offset="0"/><p>0 1 2</p></triangles>"##, "")
            .replace("1000 0 0 0 1000", "NaN 0 0 0 1000");
        assert!(read(nan.as_bytes()).unwrap_err().contains("not finite"));
        assert!(read(&b"<COLLADA><library_geometries>"[..]).is_err());
    }
}
