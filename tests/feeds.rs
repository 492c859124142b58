//! One cone 1-sigma for both device feeds: a cone of the same covariance is
//! published with the same 1-sigma and the same device status by the
//! vehicle's mapper and by the fleet, and the fleet's page marks it
//! uncertain exactly where both feeds warn.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use fleet::feed::{ConeStatus, FeedBuilder};
use fleet::fusion::{FleetMap, FleetOptions};
use fleet::report::{ConeReport, PassReport};
use ipc_types::{ConeEstimate, MapState, cone_status};

/// The feed settings a deployment starts from (the mapper's defaults).
fn settings() -> wzdx::FeedSettings {
    mapper_service::MapperServiceConfig::default().feed
}

/// Each feature's device status and description (which gives the 1-sigma).
fn statuses(feed: &[u8]) -> Vec<(String, String)> {
    let value: serde_json::Value = serde_json::from_slice(feed).unwrap();
    value["features"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            let core = &f["properties"]["core_details"];
            (core["device_status"].as_str().unwrap().to_string(), core["description"].as_str().unwrap().to_string())
        })
        .collect()
}

#[test]
fn the_same_covariance_gives_the_same_sigma_and_status_in_both_feeds() -> anyhow::Result<()> {
    // [east-east, east-north, north-north], m^2: tight; skewed but within the
    // warning; over it along one axis only (a mean of the two would not warn);
    // over it along the diagonal only (the axes alone would not).
    let covariances = [[0.01, 0.0, 0.01], [0.5, 0.3, 0.4], [1.02, 0.0, 0.02], [0.02, 0.0, 1.5], [0.6, 0.55, 0.6]];
    let mut warned = 0;
    for reported in covariances {
        // The fleet's cone from one closed pass reporting it.
        let mut map = FleetMap::new(FleetOptions::default());
        map.apply(&PassReport {
            vehicle: "v".into(),
            pass: 0,
            closed: true,
            start_unix_nanos: 0,
            end_unix_nanos: 1,
            path: vec![[40.0, -3.0001], [40.0, -2.9999]],
            range_limit_m: 60.0,
            cones: vec![ConeReport {
                anchor_id: Some(7),
                lat_deg: 40.0,
                lon_deg: -3.0,
                cov_m2: reported,
                observations: 10,
            }],
        })?;
        let fleet = FeedBuilder::new(settings(), false)?.build(&map, 1)?;
        let page = fleet.page.cones[0];
        // The fleet's covariance (the reported one with the fleet's own floor), on the vehicle's map.
        let cov = page.cov_m2;
        assert!(cov.iter().zip(reported).all(|(a, b)| (a - b).abs() < 0.05), "{cov:?} from {reported:?}");
        let mut state = MapState { n_cones: 1, ..MapState::default() };
        state.cones[0] = ConeEstimate {
            anchor_id: 7,
            status: cone_status::LOCALISED,
            lat_lon_deg: [40.0, -3.0],
            covariance_m2: [cov[0], cov[1], cov[1], cov[2]],
            ..ConeEstimate::default()
        };
        let vehicle = wzdx::to_json_bytes(&wzdx::device_feed(&settings(), &mapper_service::feed_cones(&state), 1))?;

        let (from_vehicle, from_fleet) = (statuses(&vehicle), statuses(&fleet.devices.bytes));
        assert_eq!(from_vehicle.len(), 1);
        assert_eq!(from_vehicle, from_fleet, "covariance {cov:?}");
        let warns = from_vehicle[0].0 == "warning";
        assert_eq!(warns, page.status == ConeStatus::Uncertain, "covariance {cov:?}: the page and the feeds");
        assert_eq!(warns, wzdx::horizontal_sd_m(cov) > wzdx::WARNING_STD_M, "covariance {cov:?}");
        warned += usize::from(warns);
    }
    assert_eq!(warned, 3, "the last three warn, the first two do not");
    Ok(())
}
