//! ESRI shapefiles: release and resistance polygons with their attributes, and path lines.

use std::path::Path;

use bevy::math::DVec2;
use shapefile::dbase::{FieldValue, Record};
use shapefile::{PolygonRing, Shape};

use super::crs::Crs;
use super::raster::{GisError, read_prj};

/// One polygon feature: its outer rings and holes in map coordinates, and its attributes.
#[derive(Debug, Clone)]
pub struct PolygonFeature {
    pub outer: Vec<Vec<DVec2>>,
    pub holes: Vec<Vec<DVec2>>,
    pub record: Record,
}

impl PolygonFeature {
    /// A numeric attribute, by name (case-insensitive); `Err` names what was found instead.
    pub fn number(&self, name: &str) -> Result<f64, String> {
        let field = self.record.as_ref().iter().find(|(k, _)| k.eq_ignore_ascii_case(name));
        let value = match field.map(|(_, v)| v) {
            None => {
                let mut names: Vec<&str> = self.record.as_ref().keys().map(String::as_str).collect();
                names.sort_unstable();
                return Err(format!("has no `{name}` attribute (it has: {})", names.join(", ")));
            }
            Some(FieldValue::Numeric(v)) => *v,
            Some(FieldValue::Float(v)) => v.map(f64::from),
            Some(FieldValue::Double(v)) => Some(*v),
            Some(FieldValue::Integer(v)) => Some(f64::from(*v)),
            Some(FieldValue::Character(Some(s))) => Some(s.trim().parse().map_err(|_| format!("`{name}` is `{s}`, not a number"))?),
            Some(other) => return Err(format!("`{name}` is {other:?}, not a number")),
        };
        value.ok_or_else(|| format!("`{name}` is empty"))
    }
}

fn open(path: &Path) -> Result<Vec<(Shape, Record)>, GisError> {
    shapefile::read(path).map_err(|e| GisError::new(path, e.to_string()))
}

fn ring_points<P: Copy>(points: &[P], xy: impl Fn(P) -> DVec2) -> Vec<DVec2> {
    let mut ring: Vec<DVec2> = points.iter().map(|&p| xy(p)).collect();
    // Shapefile rings repeat their first point at the end.
    if ring.len() > 1 && ring.first() == ring.last() {
        ring.pop();
    }
    ring
}

/// The polygon features of a shapefile and its CRS (its `.prj`). A file with no polygon
/// features, or with features of another type, is an error.
pub fn read_polygons(path: &Path) -> Result<(Vec<PolygonFeature>, Crs), GisError> {
    let mut features = Vec::new();
    for (i, (shape, record)) in open(path)?.into_iter().enumerate() {
        let mut f = PolygonFeature { outer: Vec::new(), holes: Vec::new(), record };
        macro_rules! rings {
            ($p:expr) => {
                for ring in $p.rings() {
                    match ring {
                        PolygonRing::Outer(pts) => f.outer.push(ring_points(pts, |p| DVec2::new(p.x, p.y))),
                        PolygonRing::Inner(pts) => f.holes.push(ring_points(pts, |p| DVec2::new(p.x, p.y))),
                    }
                }
            };
        }
        match &shape {
            Shape::NullShape => continue,
            Shape::Polygon(p) => rings!(p),
            Shape::PolygonZ(p) => rings!(p),
            Shape::PolygonM(p) => rings!(p),
            other => return Err(GisError::new(path, format!("feature {i} is a {}; polygons are needed", other.shapetype()))),
        }
        if f.outer.iter().any(|r| r.len() < 3) {
            return Err(GisError::new(path, format!("feature {i} has a ring of fewer than 3 points")));
        }
        features.push(f);
    }
    if features.is_empty() {
        return Err(GisError::new(path, "no polygon features"));
    }
    Ok((features, read_prj(path)?))
}

/// The first polyline feature of a shapefile (its parts joined in order) and its CRS.
pub fn read_line(path: &Path) -> Result<(Vec<DVec2>, Crs), GisError> {
    for (i, (shape, _)) in open(path)?.into_iter().enumerate() {
        let parts: Vec<Vec<DVec2>> = match &shape {
            Shape::NullShape => continue,
            Shape::Polyline(l) => l.parts().iter().map(|p| p.iter().map(|q| DVec2::new(q.x, q.y)).collect()).collect(),
            Shape::PolylineZ(l) => l.parts().iter().map(|p| p.iter().map(|q| DVec2::new(q.x, q.y)).collect()).collect(),
            Shape::PolylineM(l) => l.parts().iter().map(|p| p.iter().map(|q| DVec2::new(q.x, q.y)).collect()).collect(),
            other => return Err(GisError::new(path, format!("feature {i} is a {}; a polyline is needed", other.shapetype()))),
        };
        let line: Vec<DVec2> = parts.concat();
        if line.len() < 2 {
            return Err(GisError::new(path, format!("feature {i} has fewer than 2 points")));
        }
        return Ok((line, read_prj(path)?));
    }
    Err(GisError::new(path, "no polyline features"))
}
