//! GeoTIFF DEMs in and result rasters out (single band, north up, no rotation), with their
//! georeference: `ModelPixelScale`, `ModelTiepoint`, the GeoKeys and GDAL's NODATA tag.

use std::io::Cursor;

use bevy::math::{DVec2, Vec2};
use tiff::decoder::{Decoder, DecodingResult, Limits};
use tiff::encoder::{TiffEncoder, colortype::Gray32Float};
use tiff::tags::Tag;

use super::crs::{Crs, GeoKeys};
use super::raster::Georef;
use bevy_avalanche::terrain::Heightmap;
use bevy_avalanche::terrain::asc::AscHeader;

/// Reads a single-band GeoTIFF: its georeference and its samples as a heightmap (NODATA and
/// non-finite samples are holes).
pub fn read(bytes: &[u8]) -> Result<(Georef, Heightmap), String> {
    let e = |what: &str, err: tiff::TiffError| format!("{what}: {err}");
    let mut d = Decoder::new(Cursor::new(bytes)).map_err(|err| e("not a TIFF", err))?.with_limits(Limits::unlimited());
    let (w, h) = d.dimensions().map_err(|err| e("dimensions", err))?;
    let scale = d.find_tag(Tag::ModelPixelScaleTag).map_err(|err| e("ModelPixelScale", err))?;
    let tie = d.find_tag(Tag::ModelTiepointTag).map_err(|err| e("ModelTiepoint", err))?;
    if d.find_tag(Tag::ModelTransformationTag).ok().flatten().is_some() && (scale.is_none() || tie.is_none()) {
        return Err("ModelTransformation: rotated or sheared grids are not supported; warp the DEM north up (gdalwarp)".into());
    }
    let scale =
        scale.ok_or("no ModelPixelScale tag: not a GeoTIFF (georeference it, or give an .asc)")?.into_f64_vec().map_err(|err| e("ModelPixelScale", err))?;
    let tie = tie.ok_or("no ModelTiepoint tag: not a GeoTIFF")?.into_f64_vec().map_err(|err| e("ModelTiepoint", err))?;
    if scale.len() < 2 || tie.len() < 6 {
        return Err(format!("ModelPixelScale has {} values and ModelTiepoint {}; 3 and 6 are needed", scale.len(), tie.len()));
    }
    if (scale[0] - scale[1]).abs() > 1e-9 * scale[0].abs() || !(scale[0] > 0.0) {
        return Err(format!("pixels are {} × {} map units: square cells are needed (resample the DEM)", scale[0], scale[1]));
    }
    let keys = GeoKeys {
        directory: d.find_tag(Tag::GeoKeyDirectoryTag).ok().flatten().and_then(|v| v.into_u16_vec().ok()).unwrap_or_default(),
        doubles: d.find_tag(Tag::GeoDoubleParamsTag).ok().flatten().and_then(|v| v.into_f64_vec().ok()).unwrap_or_default(),
        ascii: d.find_tag(Tag::GeoAsciiParamsTag).ok().flatten().and_then(|v| v.into_string().ok()).unwrap_or_default(),
    };
    let nodata: Option<f64> =
        d.find_tag(Tag::GdalNodata).ok().flatten().and_then(|v| v.into_string().ok()).and_then(|s| s.trim_matches(['\0', ' ']).parse().ok());
    let samples = d.get_tag_unsigned::<u16>(Tag::SamplesPerPixel).unwrap_or(1);
    if samples != 1 {
        return Err(format!("{samples} bands: a single-band elevation raster is needed"));
    }
    let values: Vec<f64> = match d.read_image().map_err(|err| e("image data", err))? {
        DecodingResult::F32(v) => v.into_iter().map(f64::from).collect(),
        DecodingResult::F64(v) => v,
        DecodingResult::I16(v) => v.into_iter().map(f64::from).collect(),
        DecodingResult::U16(v) => v.into_iter().map(f64::from).collect(),
        DecodingResult::I32(v) => v.into_iter().map(f64::from).collect(),
        DecodingResult::U32(v) => v.into_iter().map(f64::from).collect(),
        DecodingResult::U8(v) => v.into_iter().map(f64::from).collect(),
        DecodingResult::I8(v) => v.into_iter().map(f64::from).collect(),
        _ => return Err("sample format not supported: use 8-64 bit integers or 32/64 bit floats".into()),
    };
    let cell = scale[0];
    // The tiepoint names the corner of pixel (i, j), or its centre when pixels are points.
    let centre_offset = if keys.pixel_is_point() { 0.0 } else { 0.5 };
    let west = tie[3] + (centre_offset - tie[0]) * cell;
    let north = tie[4] - (centre_offset - tie[1]) * cell;
    let header = AscHeader { ncols: w, nrows: h, lower_left_center: DVec2::new(west, north - (h - 1) as f64 * cell), cellsize: cell, nodata };
    let heights = values.iter().map(|&v| if Some(v) == nodata || !v.is_finite() { f32::NAN } else { v as f32 }).collect();
    let map = Heightmap::new(w, h, cell as f32, Vec2::ZERO, heights).map_err(|err| err.to_string())?;
    let crs = if keys.directory.is_empty() { Crs::default() } else { Crs::from_geokeys(keys) };
    Ok((Georef { header, crs }, map))
}

/// A 32-bit float GeoTIFF of `values` on `georef`'s grid, with its GeoKeys (or keys made from
/// its WKT) and its NODATA.
pub fn write(georef: &Georef, values: &[f32]) -> Result<Vec<u8>, String> {
    let h = &georef.header;
    let keys = match (&georef.crs.geokeys, &georef.crs.wkt) {
        (Some(k), _) => Some(k.clone()),
        (None, Some(wkt)) => Some(GeoKeys::from_wkt(wkt)),
        (None, None) => None,
    };
    let centre_offset = if keys.as_ref().is_some_and(GeoKeys::pixel_is_point) { 0.0 } else { 0.5 };
    let north = h.lower_left_center.y + (h.nrows - 1) as f64 * h.cellsize;
    let tie = [0.0, 0.0, 0.0, h.lower_left_center.x - centre_offset * h.cellsize, north + centre_offset * h.cellsize, 0.0];
    let mut out = Cursor::new(Vec::new());
    let e = |err: tiff::TiffError| err.to_string();
    let mut enc = TiffEncoder::new(&mut out).map_err(e)?;
    let mut image = enc.new_image::<Gray32Float>(h.ncols, h.nrows).map_err(e)?;
    let dir = image.encoder();
    dir.write_tag(Tag::ModelPixelScaleTag, &[h.cellsize, h.cellsize, 0.0][..]).map_err(e)?;
    dir.write_tag(Tag::ModelTiepointTag, &tie[..]).map_err(e)?;
    if let Some(k) = &keys {
        dir.write_tag(Tag::GeoKeyDirectoryTag, &k.directory[..]).map_err(e)?;
        if !k.doubles.is_empty() {
            dir.write_tag(Tag::GeoDoubleParamsTag, &k.doubles[..]).map_err(e)?;
        }
        if !k.ascii.is_empty() {
            dir.write_tag(Tag::GeoAsciiParamsTag, k.ascii.as_str()).map_err(e)?;
        }
    }
    if let Some(nd) = h.nodata {
        dir.write_tag(Tag::GdalNodata, format!("{nd}").as_str()).map_err(e)?;
    }
    image.write_data(values).map_err(e)?;
    Ok(out.into_inner())
}
