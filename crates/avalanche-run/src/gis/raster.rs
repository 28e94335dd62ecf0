//! A grid's georeference and the DEM and result rasters on it, as `.asc` (+ `.prj`) and GeoTIFF.

use std::path::{Path, PathBuf};

use bevy_avalanche::terrain::Heightmap;
use bevy_avalanche::terrain::asc::{AscHeader, parse_asc, write_asc};

use super::crs::Crs;
use super::geotiff;

/// A GIS input or output failed: the file, and what is wrong with it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}: {message}", file.display())]
pub struct GisError {
    pub file: PathBuf,
    pub message: String,
}

impl GisError {
    pub fn new(file: &Path, message: impl Into<String>) -> Self {
        Self { file: file.to_path_buf(), message: message.into() }
    }
}

/// Where a grid lies: its samples (cell centres, row 0 north) and its CRS.
#[derive(Debug, Clone, PartialEq)]
pub struct Georef {
    pub header: AscHeader,
    pub crs: Crs,
}

/// Value written where a result raster has no terrain under it.
pub const NODATA: f64 = -9999.0;

/// Reads a DEM: an ESRI ASCII grid (`.asc`, its `.prj` beside it if there is one) or a GeoTIFF
/// (`.tif`, `.tiff`; single band, north up). NODATA samples become holes.
pub fn read_dem(path: &Path) -> Result<(Georef, Heightmap), GisError> {
    let bytes = std::fs::read(path).map_err(|e| GisError::new(path, e.to_string()))?;
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or_default().to_ascii_lowercase();
    match ext.as_str() {
        "tif" | "tiff" => {
            let (mut georef, map) = geotiff::read(&bytes).map_err(|m| GisError::new(path, m))?;
            // A `.prj` beside a GeoTIFF (as GDAL's sidecar) names its CRS where the keys cannot.
            if georef.crs.wkt.is_none() {
                georef.crs.wkt = read_prj(path)?.wkt;
            }
            Ok((georef, map))
        }
        _ => {
            let text = String::from_utf8(bytes).map_err(|_| GisError::new(path, "not text: an ESRI ASCII grid (.asc) or a GeoTIFF (.tif) is expected"))?;
            let (header, map) = parse_asc(&text).map_err(|e| GisError::new(path, e.to_string()))?;
            Ok((Georef { header, crs: read_prj(path)? }, map))
        }
    }
}

/// The `.prj` beside `path`, if any.
pub fn read_prj(path: &Path) -> Result<Crs, GisError> {
    let prj = path.with_extension("prj");
    match std::fs::read_to_string(&prj) {
        Ok(text) => Ok(Crs::from_wkt(&text)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Crs::default()),
        Err(e) => Err(GisError::new(&prj, e.to_string())),
    }
}

/// Which files a raster is written as.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Formats {
    pub asc: bool,
    pub geotiff: bool,
}

/// Writes `values` (row-major on `georef`'s grid, row 0 north; NaN = no data) as `<name>.asc`
/// with a `<name>.prj` when the CRS has WKT, and `<name>.tif` with the input's GeoKeys. A CRS
/// known only as WKT (a `.prj`) cannot become GeoKeys without a CRS database: its GeoTIFF
/// carries the WKT as an ESRI PE citation (which [`read_dem`] reads back) and in a GDAL PAM
/// sidecar, `<name>.tif.aux.xml`, which GDAL and so QGIS read as the CRS. Returns the files
/// written.
pub fn write_raster(dir: &Path, name: &str, georef: &Georef, values: &[f32], formats: Formats) -> Result<Vec<PathBuf>, GisError> {
    let mut written = Vec::new();
    let header = AscHeader { nodata: Some(NODATA), ..georef.header };
    let filled: Vec<f32> = values.iter().map(|&v| if v.is_nan() { NODATA as f32 } else { v }).collect();
    if formats.asc {
        let path = dir.join(format!("{name}.asc"));
        crate::atomic::write(&path, write_asc(&header, &filled)).map_err(|e| GisError::new(&path, e.to_string()))?;
        written.push(path);
        if let Some(wkt) = &georef.crs.wkt {
            let prj = dir.join(format!("{name}.prj"));
            crate::atomic::write(&prj, wkt).map_err(|e| GisError::new(&prj, e.to_string()))?;
            written.push(prj);
        }
    }
    if formats.geotiff {
        let path = dir.join(format!("{name}.tif"));
        let bytes = geotiff::write(&Georef { header, crs: georef.crs.clone() }, &filled).map_err(|m| GisError::new(&path, m))?;
        crate::atomic::write(&path, bytes).map_err(|e| GisError::new(&path, e.to_string()))?;
        written.push(path);
        if let (None, Some(wkt)) = (&georef.crs.geokeys, &georef.crs.wkt) {
            let aux = dir.join(format!("{name}.tif.aux.xml"));
            let xml = format!("<PAMDataset>\n  <SRS>{}</SRS>\n</PAMDataset>\n", xml_escape(wkt));
            crate::atomic::write(&aux, xml).map_err(|e| GisError::new(&aux, e.to_string()))?;
            written.push(aux);
        }
    }
    Ok(written)
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}
