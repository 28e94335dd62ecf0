//! GIS formats as avalanche practitioners have them: DEMs and result rasters as ESRI ASCII grids
//! (with a `.prj` beside them) and GeoTIFF, release, resistance and path features as ESRI
//! shapefiles. Pure Rust (the `tiff` and `shapefile` crates), so GDAL stays out of the build.

pub mod crs;
pub mod geotiff;
pub mod raster;
pub mod shp;

pub use crs::Crs;
pub use raster::{Georef, GisError, read_dem, write_raster};
