//! Offline validation of a device feed against the bundled WZDx v4.2 schemas.

use std::collections::HashMap;

use jsonschema::error::ValidationErrorKind;
use jsonschema::{Retrieve, Uri, ValidationError};
use serde_json::Value;

use crate::error::SchemaError;
use crate::feed::is_wgs84;
use crate::schemas::{self, DEVICE_FEED_URL, WORK_ZONE_FEED_URL};

/// Checks a JSON document against WZDx v4.2 `DeviceFeed.json`, offline.
///
/// Built once (compiling the schemas takes a few milliseconds), then reusable and `Sync`.
/// Besides the schema, with `format` checked (`date-time`, `email`, `uri`), it checks two rules
/// the schema cannot express: every position is WGS84 (longitude in [-180, 180], latitude in
/// [-90, 90], as GeoJSON requires) and feature ids are unique.
pub struct Validator {
    schema: jsonschema::Validator,
    root: &'static str,
}

impl std::fmt::Debug for Validator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Validator").field("schema", &self.root).finish_non_exhaustive()
    }
}

/// Serves every `$ref` (WZDx `raw.githubusercontent.com` and `geojson.org` URLs) from the
/// embedded files, and refuses anything else: validation never touches the network.
struct BundledSchemas;

impl Retrieve for BundledSchemas {
    fn retrieve(&self, uri: &Uri<String>) -> Result<Value, Box<dyn std::error::Error + Send + Sync>> {
        let Some(text) = schemas::schema_text(uri.as_str()) else {
            return Err(format!("{uri} is not among the bundled schemas (validation is offline)").into());
        };
        Ok(serde_json::from_str(text)?)
    }
}

impl Validator {
    /// Compiles the bundled `DeviceFeed.json` and everything it references.
    pub fn new() -> Result<Self, SchemaError> {
        Self::for_root(DEVICE_FEED_URL)
    }

    /// The same for a work zone feed: `WorkZoneFeed.json`, road events.
    pub fn work_zone_feed() -> Result<Self, SchemaError> {
        Self::for_root(WORK_ZONE_FEED_URL)
    }

    fn for_root(url: &'static str) -> Result<Self, SchemaError> {
        let text = schemas::schema_text(url).unwrap_or_default();
        let root: Value = serde_json::from_str(text).map_err(|source| SchemaError::Json { url, source })?;
        let schema = jsonschema::draft7::options()
            .should_validate_formats(true)
            .with_retriever(BundledSchemas)
            .build(&root)
            .map_err(|error| SchemaError::Compile(Box::new(error)))?;
        Ok(Self { schema, root: url })
    }

    /// `Ok` if `feed` is a valid device feed, else every problem found, each as
    /// `JSON-POINTER: message` (`(root)` for the document itself): the schema's findings in
    /// the order jsonschema reports them, then the WGS84 and id checks, without duplicates.
    pub fn validate(&self, feed: &Value) -> Result<(), Vec<String>> {
        let mut messages = Vec::new();
        for error in self.schema.iter_errors(feed) {
            push_schema_error(&error, &mut messages);
        }
        push_feature_errors(feed, &mut messages);
        let mut seen = std::collections::HashSet::new();
        messages.retain(|message| seen.insert(message.clone()));
        if messages.is_empty() { Ok(()) } else { Err(messages) }
    }
}

fn pointer_or_root(pointer: &str) -> &str {
    if pointer.is_empty() { "(root)" } else { pointer }
}

/// One line per error. An object or array is not printed in full (a failing feature would
/// fill a screen); the path says which one it is.
///
/// `oneOf`/`anyOf` failures say only that no branch matched. WZDx picks the branch by a `const`
/// (`device_type`), so a branch whose errors include a failed `const` is the wrong branch and is
/// skipped; the errors of the remaining branches, the device type's own, say what is wrong.
fn push_schema_error(error: &ValidationError<'_>, messages: &mut Vec<String>) {
    let path = pointer_or_root(error.instance_path().as_str()).to_owned();
    let message = match error.instance().as_ref() {
        Value::Object(_) | Value::Array(_) => error.masked_with("the value").to_string(),
        _ => error.to_string(),
    };
    messages.push(format!("{path}: {message}"));
    if let ValidationErrorKind::OneOfNotValid { context } | ValidationErrorKind::AnyOf { context } = error.kind() {
        let is_discriminated_out = |branch: &[ValidationError<'static>]| {
            branch.iter().any(|e| matches!(e.kind(), ValidationErrorKind::Constant { .. }))
        };
        for branch in context.iter().filter(|branch| !is_discriminated_out(branch)) {
            for nested in branch {
                push_schema_error(nested, messages);
            }
        }
    }
}

/// The WGS84 range and id uniqueness of each feature, where the schema's structure is there
/// to check (the schema errors already cover a missing one).
fn push_feature_errors(feed: &Value, messages: &mut Vec<String>) {
    let Some(features) = feed.get("features").and_then(Value::as_array) else {
        return;
    };
    let mut first_index_of_id: HashMap<&str, usize> = HashMap::new();
    for (index, feature) in features.iter().enumerate() {
        // A point's `[lon, lat]`, or a line's or a multipoint's list of them.
        let coordinates = feature.pointer("/geometry/coordinates").and_then(Value::as_array);
        let positions: Vec<(String, &Vec<Value>)> = match coordinates {
            Some(c) if c.first().is_some_and(Value::is_array) => c
                .iter()
                .enumerate()
                .filter_map(|(k, p)| Some((format!("/features/{index}/geometry/coordinates/{k}"), p.as_array()?)))
                .collect(),
            Some(c) => vec![(format!("/features/{index}/geometry/coordinates"), c)],
            None => Vec::new(),
        };
        for (at, position) in positions {
            let [Some(lon_deg), Some(lat_deg)] = [position.first(), position.get(1)].map(|c| c.and_then(Value::as_f64))
            else {
                continue;
            };
            if is_wgs84(lon_deg, lat_deg) {
                continue;
            }
            if !(-180.0..=180.0).contains(&lon_deg) {
                messages
                    .push(format!("{at}/0: longitude {lon_deg} is outside [-180, 180] (GeoJSON is WGS84 [lon, lat])"));
            }
            if !(-90.0..=90.0).contains(&lat_deg) {
                messages.push(format!("{at}/1: latitude {lat_deg} is outside [-90, 90] (GeoJSON is WGS84 [lon, lat])"));
            }
        }
        if let Some(id) = feature.get("id").and_then(Value::as_str) {
            if let Some(first_index) = first_index_of_id.get(id) {
                messages.push(format!("/features/{index}/id: \"{id}\" is also the id of /features/{first_index}"));
            } else {
                first_index_of_id.insert(id, index);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use serde_json::json;

    #[test]
    fn compiles_from_the_bundled_files_only() {
        Validator::new().unwrap();
    }

    #[test]
    fn retriever_refuses_unbundled_urls() {
        let uri = jsonschema::uri::from_str("https://example.invalid/schema.json").unwrap();
        assert!(BundledSchemas.retrieve(&uri).is_err());
        let uri = jsonschema::uri::from_str("https://geojson.org/schema/Point.json").unwrap();
        assert_eq!(BundledSchemas.retrieve(&uri).unwrap()["title"], "GeoJSON Point");
    }

    #[test]
    fn rejects_a_non_object() {
        let errors = Validator::new().unwrap().validate(&json!(42)).unwrap_err();
        assert!(errors.iter().any(|e| e.starts_with("(root): 42 is not of type \"object\"")), "{errors:?}");
    }
}
