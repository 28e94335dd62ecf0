//! The coordinate reference system a grid or a shapefile carries, kept as its files hold it
//! (WKT from a `.prj`, GeoKeys from a GeoTIFF) so that every output carries it unchanged.

/// A GeoTIFF's georeferencing keys, copied verbatim to the GeoTIFFs we write.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct GeoKeys {
    /// `GeoKeyDirectoryTag` (34735): the header and the key entries.
    pub directory: Vec<u16>,
    /// `GeoDoubleParamsTag` (34736).
    pub doubles: Vec<f64>,
    /// `GeoAsciiParamsTag` (34737).
    pub ascii: String,
}

/// GeoKey ids used here (GeoTIFF 1.1, §7).
pub mod key {
    pub const MODEL_TYPE: u16 = 1024;
    pub const RASTER_TYPE: u16 = 1025;
    pub const CITATION: u16 = 1026;
    pub const GEOGRAPHIC_TYPE: u16 = 2048;
    pub const PROJECTED_TYPE: u16 = 3072;
    pub const PROJECTED_CITATION: u16 = 3073;
    /// "user-defined" as a key value.
    pub const USER_DEFINED: u16 = 32767;
    /// `RASTER_TYPE` value: the tiepoint is a pixel's centre (1 is its corner).
    pub const PIXEL_IS_POINT: u16 = 2;
}

/// The prefix GDAL reads in a citation key as the CRS's ESRI WKT.
const ESRI_PE: &str = "ESRI PE String = ";

impl GeoKeys {
    /// The value of a short (inline) key.
    pub fn short(&self, id: u16) -> Option<u16> {
        self.entries().find(|e| e[0] == id && e[1] == 0).map(|e| e[3])
    }

    /// The text of an ASCII key (without GeoTIFF's `|` terminator).
    pub fn text(&self, id: u16) -> Option<&str> {
        let e = self.entries().find(|e| e[0] == id && e[1] == 34737)?;
        let (count, offset) = (e[2] as usize, e[3] as usize);
        self.ascii.get(offset..offset + count).map(|s| s.trim_end_matches(['|', '\0']))
    }

    fn entries(&self) -> impl Iterator<Item = &[u16]> {
        let n = self.directory.get(3).copied().unwrap_or(0) as usize;
        self.directory.get(4..).unwrap_or_default().chunks_exact(4).take(n)
    }

    /// Keys for a projected CRS given only as WKT: user-defined, with the WKT as an ESRI PE
    /// citation (which GDAL, and so QGIS, reads back as the CRS).
    pub fn from_wkt(wkt: &str) -> Self {
        let ascii = format!("{ESRI_PE}{wkt}|");
        let directory = vec![
            1,
            1,
            0,
            4, // version 1.1.0, 4 keys
            key::MODEL_TYPE,
            0,
            1,
            1, // projected
            key::RASTER_TYPE,
            0,
            1,
            1, // pixel is area
            key::PROJECTED_TYPE,
            0,
            1,
            key::USER_DEFINED,
            key::PROJECTED_CITATION,
            34737,
            ascii.len() as u16,
            0,
        ];
        Self { directory, doubles: Vec::new(), ascii }
    }

    /// Whether the tiepoint names a pixel's centre rather than its corner.
    pub fn pixel_is_point(&self) -> bool {
        self.short(key::RASTER_TYPE) == Some(key::PIXEL_IS_POINT)
    }
}

/// A CRS as its source gave it; empty when the input had none.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Crs {
    /// WKT, from a `.prj` (or an ESRI PE citation in a GeoTIFF).
    pub wkt: Option<String>,
    /// GeoKeys, from a GeoTIFF.
    pub geokeys: Option<GeoKeys>,
}

impl Crs {
    /// From a `.prj`'s text.
    pub fn from_wkt(wkt: &str) -> Self {
        let wkt = wkt.trim();
        Self { wkt: (!wkt.is_empty()).then(|| wkt.to_string()), geokeys: None }
    }

    /// From a GeoTIFF's keys; an ESRI PE citation also gives the WKT.
    pub fn from_geokeys(keys: GeoKeys) -> Self {
        let wkt = [key::PROJECTED_CITATION, key::CITATION].into_iter().find_map(|k| keys.text(k).and_then(|t| t.strip_prefix(ESRI_PE)).map(str::to_string));
        Self { wkt, geokeys: Some(keys) }
    }

    pub fn is_known(&self) -> bool {
        self.wkt.is_some() || self.geokeys.is_some()
    }

    /// The EPSG code, from the keys (a registered projected or geographic type) or from the
    /// WKT's outermost `AUTHORITY["EPSG",…]` / `ID["EPSG",…]`.
    pub fn epsg(&self) -> Option<u32> {
        if let Some(k) = &self.geokeys {
            for id in [key::PROJECTED_TYPE, key::GEOGRAPHIC_TYPE] {
                if let Some(v) = k.short(id).filter(|&v| v != key::USER_DEFINED && v != 0) {
                    return Some(v.into());
                }
            }
        }
        let wkt = self.wkt.as_deref()?;
        // The outermost element's authority comes last in WKT 1 and 2.
        let at = wkt.rfind("AUTHORITY[\"EPSG\"").or_else(|| wkt.rfind("ID[\"EPSG\""))?;
        let digits: String = wkt[at..].split(',').nth(1)?.chars().filter(char::is_ascii_digit).collect();
        digits.parse().ok()
    }

    /// A short name for messages: the EPSG code, else the WKT's first quoted name.
    pub fn name(&self) -> String {
        if let Some(code) = self.epsg() {
            return format!("EPSG:{code}");
        }
        match self.wkt.as_deref().and_then(|w| w.split('"').nth(1)) {
            Some(name) => name.to_string(),
            None if self.geokeys.is_some() => "a user-defined GeoTIFF CRS".into(),
            None => "none".into(),
        }
    }

    /// Whether two CRSs are the same: `None` when either is unknown (nothing to check); by EPSG
    /// code when both have one, else by their WKT (spaces and case aside).
    pub fn same_as(&self, other: &Crs) -> Option<bool> {
        if !self.is_known() || !other.is_known() {
            return None;
        }
        if let (Some(a), Some(b)) = (self.epsg(), other.epsg()) {
            return Some(a == b);
        }
        let norm = |w: &str| w.chars().filter(|c| !c.is_whitespace()).collect::<String>().to_ascii_lowercase();
        match (&self.wkt, &other.wkt) {
            (Some(a), Some(b)) => Some(norm(a) == norm(b)),
            // Keys without an EPSG code against a WKT: no way to compare without a CRS database.
            _ => None,
        }
    }
}
