//! The WZDx v4.2 and GeoJSON schema files, embedded so validation needs neither the network
//! nor a working directory.

/// Where the WZDx v4.2 schemas say they live: the `$id` prefix of every WZDx file.
const WZDX_BASE: &str = "https://raw.githubusercontent.com/usdot-jpo-ode/wzdx/main/schemas/4.2/";
/// The `$id` prefix of the GeoJSON schemas that WZDx references by absolute URL.
const GEOJSON_BASE: &str = "https://geojson.org/schema/";

/// The URL (the schema's `$id`) of the root schema of a device feed.
pub(crate) const DEVICE_FEED_URL: &str =
    "https://raw.githubusercontent.com/usdot-jpo-ode/wzdx/main/schemas/4.2/DeviceFeed.json";
/// The URL (the schema's `$id`) of the root schema of a work zone feed.
pub(crate) const WORK_ZONE_FEED_URL: &str =
    "https://raw.githubusercontent.com/usdot-jpo-ode/wzdx/main/schemas/4.2/WorkZoneFeed.json";

macro_rules! bundled {
    ($($base:ident $dir:literal $name:literal),* $(,)?) => {
        /// Every bundled schema: (file name relative to its base, `$id` base, text).
        const FILES: &[(&str, &str, &str)] = &[
            $(($name, $base, include_str!(concat!("../schemas/", $dir, $name))),)*
        ];
    };
}

bundled! {
    WZDX_BASE "" "BoundingBox.json",
    WZDX_BASE "" "DeviceFeed.json",
    WZDX_BASE "" "Direction.json",
    WZDX_BASE "" "FeedInfo.json",
    WZDX_BASE "" "RoadEventFeature.json",
    WZDX_BASE "" "WorkZoneFeed.json",
    GEOJSON_BASE "geojson/" "Feature.json",
    GEOJSON_BASE "geojson/" "FeatureCollection.json",
    GEOJSON_BASE "geojson/" "GeoJSON.json",
    GEOJSON_BASE "geojson/" "Geometry.json",
    GEOJSON_BASE "geojson/" "GeometryCollection.json",
    GEOJSON_BASE "geojson/" "LineString.json",
    GEOJSON_BASE "geojson/" "MultiLineString.json",
    GEOJSON_BASE "geojson/" "MultiPoint.json",
    GEOJSON_BASE "geojson/" "MultiPolygon.json",
    GEOJSON_BASE "geojson/" "Point.json",
    GEOJSON_BASE "geojson/" "Polygon.json",
}

/// The text of the bundled schema whose `$id` is `url` (a fragment is ignored).
pub(crate) fn schema_text(url: &str) -> Option<&'static str> {
    let document = url.split_once('#').map_or(url, |(document, _fragment)| document);
    FILES.iter().find(|(name, base, _)| document.strip_prefix(base) == Some(name)).map(|(_, _, text)| *text)
}

/// Every bundled schema as (`$id` URL, text).
#[cfg(test)]
fn all() -> impl Iterator<Item = (String, &'static str)> {
    FILES.iter().map(|(name, base, text)| (format!("{base}{name}"), *text))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use serde_json::Value;

    fn refs(value: &Value, out: &mut Vec<String>) {
        match value {
            Value::Object(map) => {
                if let Some(Value::String(target)) = map.get("$ref") {
                    out.push(target.clone());
                }
                map.values().for_each(|v| refs(v, out));
            }
            Value::Array(items) => items.iter().for_each(|v| refs(v, out)),
            _ => {}
        }
    }

    #[test]
    fn each_file_is_bundled_under_its_own_id() {
        for (url, text) in all() {
            let schema: Value = serde_json::from_str(text).unwrap();
            assert_eq!(schema["$id"], Value::String(url.clone()));
            assert_eq!(schema_text(&url), Some(text));
        }
        assert!(schema_text(DEVICE_FEED_URL).is_some());
        assert!(schema_text("https://geojson.org/schema/Point.json#/properties").is_some());
        assert_eq!(schema_text("https://example.invalid/DeviceFeed.json"), None);
    }

    #[test]
    fn every_absolute_ref_is_bundled() {
        let mut targets = Vec::new();
        for (_, text) in all() {
            refs(&serde_json::from_str(text).unwrap(), &mut targets);
        }
        let absolute: Vec<_> = targets.iter().filter(|t| !t.starts_with('#')).collect();
        assert!(absolute.iter().any(|t| t.starts_with(GEOJSON_BASE)), "{absolute:?}");
        for target in absolute {
            assert!(schema_text(target).is_some(), "{target} is referenced but not bundled");
        }
    }
}
