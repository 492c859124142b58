//! The fleet service for real: reports published on Zenoh over TCP by a
//! separate session, the map served over HTTP, the feed validated against
//! the WZDx schemas, conditional requests answered 304, a bad message
//! counted, and a restart from the store giving back the same map.

// A test that cannot go on should stop.
#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::time::{Duration, Instant};

use fleet::report::{ConeReport, PassReport};
use fleet::service::{FleetConfig, ZenohSettings, start, vehicle_key};
use formats::frame::LocalFrame;

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

fn config(store: &std::path::Path, zenoh_port: u16) -> FleetConfig {
    FleetConfig {
        store: store.to_path_buf(),
        http: "127.0.0.1:0".parse().unwrap(),
        zenoh: ZenohSettings { listen: vec![format!("tcp/127.0.0.1:{zenoh_port}")], ..ZenohSettings::default() },
        feed: wzdx::FeedSettings {
            publisher: "conemap tests".into(),
            data_source_id: "0f5b8f3e-8a0d-4a34-9d0c-2d8f5e0b7a11".into(),
            organization_name: "conemap".into(),
            road_names: vec!["test road".into()],
        },
        options: Default::default(),
        snapshot_every: 3,
        validate_feed: true,
    }
}

fn report(vehicle: &str, pass: u64, cones: &[(u32, [f64; 2])]) -> PassReport {
    let frame = LocalFrame::new(47.0, 8.0);
    PassReport {
        vehicle: vehicle.into(),
        pass,
        closed: true,
        start_unix_nanos: pass * 10,
        end_unix_nanos: pass * 10 + 5,
        path: vec![frame.to_geodetic([-40.0, 0.0]), frame.to_geodetic([40.0, 0.0])],
        range_limit_m: 50.0,
        cones: cones.iter().map(|(id, p)| ConeReport::at_local(&frame, Some(*id), *p, [0.01, 0.0, 0.02], 20)).collect(),
    }
}

fn get(url: &str, etag: Option<&str>) -> (u16, Option<String>, String) {
    let mut request = ureq::get(url);
    if let Some(tag) = etag {
        request = request.header("If-None-Match", tag);
    }
    let mut response = request.call().expect(url);
    let tag = response.headers().get("etag").and_then(|v| v.to_str().ok()).map(str::to_owned);
    let status = response.status().as_u16();
    (status, tag, response.body_mut().read_to_string().unwrap_or_default())
}

fn health(base: &str) -> serde_json::Value {
    serde_json::from_str(&get(&format!("{base}/health"), None).2).unwrap()
}

fn wait_for(what: &str, mut done: impl FnMut() -> bool) {
    let deadline = Instant::now() + Duration::from_secs(20);
    while !done() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// A fleet service on `store` (a fresh directory named `name` unless it is
/// reopened), and a vehicle's Zenoh session connected to it.
struct Served {
    running: fleet::service::Running,
    stop: tokio::sync::oneshot::Sender<()>,
    base: String,
    session: zenoh::Session,
}

async fn serve(store: &std::path::Path) -> Served {
    let port = free_port();
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let running = start(config(store, port), async move {
        let _ = stopped.await;
    })
    .await
    .expect("fleet service");
    let base = format!("http://{}", running.http);
    let vehicle = ZenohSettings { connect: vec![format!("tcp/127.0.0.1:{port}")], ..ZenohSettings::default() };
    let session = zenoh::open(vehicle.config().unwrap()).await.unwrap();
    Served { running, stop, base, session }
}

impl Served {
    /// Send `report` until the fleet shows `cones` cones: the vehicle's
    /// session may take a moment to join.
    async fn send_until(&self, report: &PassReport, cones: u64) {
        for _ in 0..200 {
            self.session.put(vehicle_key(&report.vehicle), serde_json::to_vec(report).unwrap()).await.unwrap();
            let b = self.base.clone();
            if tokio::task::spawn_blocking(move || health(&b)["cones"].as_u64()).await.unwrap() == Some(cones) {
                return;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        panic!("the fleet never took the report");
    }

    async fn stop(self) {
        self.session.close().await.unwrap();
        self.stop.send(()).unwrap();
        self.running.task.await.unwrap().expect("a clean stop");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reports_over_zenoh_become_a_valid_feed_that_survives_a_restart() {
    let store = std::env::temp_dir().join(format!("conemap-fleet-service-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&store);
    let fleet = serve(&store).await;
    let (base, session) = (fleet.base.clone(), &fleet.session);
    let cones = [(11, [0.0, 5.0]), (12, [10.0, 6.0]), (13, [5.0, 12.0])];
    fleet.send_until(&report("van-7", 0, &cones), 3).await;
    for pass in 1..5 {
        session.put(vehicle_key("van-7"), serde_json::to_vec(&report("van-7", pass, &cones)).unwrap()).await.unwrap();
    }
    session.put(vehicle_key("van-7"), b"not json".to_vec()).await.unwrap();
    session.put(vehicle_key("bus-1"), serde_json::to_vec(&report("van-7", 9, &cones)).unwrap()).await.unwrap();

    let b = base.clone();
    let (before, feed) = tokio::task::spawn_blocking(move || {
        wait_for("five passes and two bad messages", || {
            let h = health(&b);
            h["counters"]["passes_closed"].as_u64() == Some(5) && h["undecodable"].as_u64() == Some(2)
        });
        let (status, tag, body) = get(&format!("{b}/wzdx"), None);
        assert_eq!(status, 200);
        let feed: serde_json::Value = serde_json::from_str(&body).unwrap();
        wzdx::Validator::new().unwrap().validate(&feed).expect("a valid WZDx v4.2 device feed");
        assert_eq!(feed["features"].as_array().map(Vec::len), Some(3));
        let tag = tag.expect("an ETag");
        assert_eq!(get(&format!("{b}/wzdx"), Some(&tag)).0, 304, "the client's copy is current");
        assert_eq!(get(&format!("{b}/wzdx"), Some("\"stale\"")).0, 200);
        // The work zone feed: the three cones are one zone, one road event
        // that every cone of the device feed names.
        let (status, zone_tag, zone_body) = get(&format!("{b}/wzdx/workzones"), None);
        assert_eq!(status, 200);
        let zones: serde_json::Value = serde_json::from_str(&zone_body).unwrap();
        wzdx::Validator::work_zone_feed().unwrap().validate(&zones).expect("a valid WZDx v4.2 work zone feed");
        let events = zones["features"].as_array().unwrap();
        assert_eq!(events.len(), 1, "{zones}");
        for cone in feed["features"].as_array().unwrap() {
            assert_eq!(cone["properties"]["marked_locations"][0]["road_event_id"], events[0]["id"], "{cone}");
        }
        let zone_tag = zone_tag.expect("an ETag");
        assert_ne!(zone_tag, tag, "each feed has its own tag");
        assert_eq!(get(&format!("{b}/wzdx/workzones"), Some(&zone_tag)).0, 304);
        let page = get(&format!("{b}/"), None).2;
        assert!(page.contains("<svg") && page.contains("\"track_id\""), "the page carries its data");
        (get(&format!("{b}/cones.json"), None).2, body)
    })
    .await
    .unwrap();

    fleet.stop().await;

    // Started again on the same store: the same map, nothing lost.
    let again = serve(&store).await;
    let b = again.base.clone();
    let (after, feed_after) = tokio::task::spawn_blocking(move || {
        (get(&format!("{b}/cones.json"), None).2, get(&format!("{b}/wzdx"), None).2)
    })
    .await
    .unwrap();
    let strip = |s: &str| {
        let mut v: serde_json::Value = serde_json::from_str(s).unwrap();
        v["version"] = serde_json::Value::Null;
        v
    };
    assert_eq!(strip(&after), strip(&before), "the map after a restart");
    // The same devices; the feed made again says when it was made (a
    // restart that crosses a second boundary dates it a second later).
    let features = |s: &str| {
        let mut f = serde_json::from_str::<serde_json::Value>(s).unwrap()["features"].clone();
        for d in f.as_array_mut().into_iter().flatten() {
            d["properties"]["core_details"]["update_date"] = serde_json::Value::Null;
        }
        f
    };
    assert_eq!(features(&feed_after), features(&feed));
    again.stop().await;
    std::fs::remove_dir_all(&store).unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_page_lists_the_zones_and_draws_the_latest_fitted_in_a_real_headless_browser() {
    let store = std::env::temp_dir().join(format!("conemap-fleet-page-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&store);
    let fleet = serve(&store).await;
    let base = fleet.base.clone();
    let cones = [(21, [0.0, 5.0]), (22, [12.0, 4.0]), (23, [14.0, 10.0]), (24, [2.0, 11.0])];
    fleet.send_until(&report("van-2", 0, &cones), 4).await;
    // A second zone a kilometre east, seen later: the page draws it, fitted.
    let far: Vec<(u32, [f64; 2])> = cones.iter().map(|(id, [e, n])| (id + 10, [e + 1000.0, *n])).collect();
    let mut far_report = report("van-2", 1, &far);
    let frame = LocalFrame::new(47.0, 8.0);
    far_report.path = vec![frame.to_geodetic([960.0, 0.0]), frame.to_geodetic([1040.0, 0.0])];
    fleet.send_until(&far_report, 8).await;
    let browser = fleet::browser::chromium().unwrap();
    let profile = store.join("browser-profile");
    let url = format!("{base}/");
    let dom =
        tokio::task::spawn_blocking(move || fleet::browser::dump_dom(&browser, &url, &profile)).await.unwrap().unwrap();
    // What the page's script drew (the page as served has no cone element at all).
    assert_eq!(dom.matches("class=\"cone ").count(), 4, "{dom}");
    // Coloured by status: each of one closed pass so far.
    assert_eq!(dom.matches("data-status=\"one_pass\"").count(), 4, "{dom}");
    // The pass that drove by the zone drawn, as a line across the view.
    assert_eq!(dom.matches("class=\"path\"").count(), 1, "{dom}");
    assert_eq!(dom.matches("class=\"ellipse\"").count(), 4, "{dom}");
    assert_eq!(dom.matches("class=\"zone\"").count(), 1, "{dom}");
    for id in [31, 32, 33, 34] {
        assert!(dom.contains(&format!("data-anchor=\"{id}\"")), "cone {id} drawn");
    }
    assert!(!dom.contains("data-anchor=\"21\""), "the other zone is in the list, not drawn");
    assert_eq!(dom.matches("<tr").count(), 1 + 2 + 1 + 4, "the zone list's two rows and the cone table's four: {dom}");
    assert!(dom.contains("data-cones=\"4\""));
    // The view fits the cones: all inside the drawing's margins, spread over
    // most of it (not in a corner about the frame's origin), with a scale
    // bar of a round length and a north arrow.
    let attr = |tag: &str, name: &str| -> f64 {
        let at = tag.find(&format!(" {name}=\"")).unwrap_or_else(|| panic!("{name} in {tag}")) + name.len() + 3;
        tag[at..].split('"').next().unwrap().parse().unwrap()
    };
    let circles: Vec<&str> = dom.split("<circle").skip(1).filter(|t| t.contains("class=\"cone ")).collect();
    let xs: Vec<f64> = circles.iter().map(|t| attr(t, "cx")).collect();
    let ys: Vec<f64> = circles.iter().map(|t| attr(t, "cy")).collect();
    assert!(
        xs.iter().chain(&ys).all(|v| (40.0..=860.0).contains(v)) && ys.iter().all(|y| *y <= 560.0),
        "{xs:?} {ys:?}"
    );
    let spread = |v: &[f64]| {
        v.iter().copied().fold(f64::NEG_INFINITY, f64::max) - v.iter().copied().fold(f64::INFINITY, f64::min)
    };
    assert!(spread(&xs) > 400.0 || spread(&ys) > 400.0, "the cones fill the view: {xs:?} {ys:?}");
    let scale = dom.split("data-scale-m=\"").nth(1).and_then(|t| t.split('"').next()).unwrap().parse::<f64>().unwrap();
    let mantissa = scale / 10f64.powf(scale.log10().floor());
    assert!([1.0, 2.0, 5.0].iter().any(|m| (mantissa - m).abs() < 1e-9), "a round scale: {scale} m");
    assert!(dom.contains("class=\"north\""));
    fleet.stop().await;
    std::fs::remove_dir_all(&store).unwrap();
}
