//! A synthetic drive recorded to an `.rrd` file, checked with the rerun CLI.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{ANCHORS, BINS, bin, drive_rotating, log_bin, map, rotating_recorder, rrd, scratch_dir, truths};
use visualiser::{RecordError, Recorder};

#[test]
fn a_drive_is_recorded_as_a_valid_rrd_with_every_entity() {
    let dir = scratch_dir("drive");
    let file = dir.join("drive.rrd");
    let mut recorder = Recorder::open(Some(&file), None, true).unwrap();
    // Truth first, before any frame is known: it must still show up.
    for truth in truths() {
        recorder.log_truth(&truth).unwrap();
    }
    for k in 0..BINS {
        log_bin(&mut recorder, k);
    }
    // An anchor that found no slot free is named, once.
    for k in [BINS, BINS + 1] {
        let mut full = bin(k);
        (full.refused_anchor_id, full.refused_ranges) = (4242, 2);
        recorder.log_bin(&full).unwrap();
    }
    // The last map again: the same map, not logged twice.
    recorder.log_map(&map(BINS - 1)).unwrap();
    let counters = recorder.finish().unwrap();
    assert_eq!(counters.refused_anchors, 1);
    assert_eq!((counters.bins, counters.denoised, counters.maps), (BINS + 2, BINS, BINS + 1));
    assert_eq!(counters.maps_unchanged, 1, "every synthetic map differs from the one before but the repeat");
    assert_eq!(counters.truths, ANCHORS.len() as u64);
    assert_eq!(counters.poses, BINS);
    // The first pose comes before the first bin, which brings the frame.
    assert_eq!(counters.poses_without_frame, 1);
    assert_eq!(counters.frame_changes, 1);
    // Residuals from the second bin on: the first map comes after the first denoised bin.
    assert!(counters.residuals > 0 && counters.residuals < counters.denoised * ANCHORS.len() as u64, "{counters:?}");

    rrd(&["verify"], &file);
    // `-vv`: every chunk's metadata (entity, timelines, components), not the data.
    let printed = rrd(&["print", "-vv"], &file);
    for entity in [
        "world/tag",
        "world/tag_path",
        "world/antenna",
        "world/cones",
        "world/cones/ellipses",
        "world/polygon",
        "world/truth",
        "ranges/events/101",
        "ranges/raw/101",
        "ranges/denoised/104",
        "uncertainty/101",
        "residuals/101",
        "vehicle/heading_deg",
        "map/localised_cones",
        visualiser::record::REFUSED_ANCHORS,
    ] {
        assert!(printed.contains(entity), "`{entity}` is not in the recording:\n{printed}");
    }
    assert!(printed.contains(visualiser::SENSOR_TIME), "no sensor_time timeline:\n{printed}");
    // The map is 3-D on the ground plane (2-D views draw north down), under z-up world axes.
    for archetype in ["Points3D", "LineStrips3D", "ViewCoordinates"] {
        assert!(printed.contains(&format!("archetype: {archetype}")), "no `{archetype}`:\n{printed}");
    }
    for archetype in ["Points2D", "LineStrips2D"] {
        assert!(!printed.contains(archetype), "`{archetype}` in the recording:\n{printed}");
    }
    // `-vvv`: the data too. `world`'s one chunk holds RIGHT_HAND_Z_UP: x right (3), y forward (5), z up (1).
    let data = rrd(&["print", "-vvv"], &file);
    let world = data.split("Chunk(").find(|chunk| chunk.contains(" - /world - ")).unwrap_or_default();
    assert!(world.contains("ViewCoordinates:xyz") && world.contains("[[3, 5, 1]]"), "`world`:\n{world}");
    assert!(data.contains("anchor 4242: no slot free"), "the refused anchor is not named");
    // The layout it opens with: a blueprint store of the same application, made active.
    assert!(data.contains("BlueprintActivationCommand(StoreId(Blueprint, \"conemap\""), "no blueprint:\n{data}");
    assert!(data.contains(" - /viewport - "), "the blueprint has no viewport");
    for view in [
        "Map",
        "Ranges per anchor (m)",
        "Model uncertainty per anchor (1-sigma, m)",
        "Residual per anchor (denoised minus range to the estimate, m)",
        "Diagnostics",
    ] {
        assert!(data.contains(view), "the blueprint has no `{view}` view");
    }
    let stats = rrd(&["stats"], &file);
    assert!(stats.contains("/world/cones/ellipses") && stats.contains("/world/truth"), "{stats}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_recorder_needs_somewhere_to_record_to() {
    assert!(matches!(Recorder::open(None, None, false), Err(RecordError::NoSink)));
    let err = Recorder::open(None, Some("not a url"), false).err();
    assert!(matches!(err, Some(RecordError::Open(_))), "{err:?}");
    let dir = scratch_dir("bad-path");
    let err = Recorder::open(Some(&dir.join("missing/dir/x.rrd")), None, false).err();
    assert!(matches!(err, Some(RecordError::Open(_))), "{err:?}");
}

#[test]
fn a_recording_rotates_into_segments_that_each_open_with_the_static_entities() {
    let dir = scratch_dir("rotate");
    let (mut recorder, file) = rotating_recorder(&dir);
    let rotations = drive_rotating(&mut recorder);
    let counters = recorder.finish().unwrap();
    assert!(rotations >= 2, "{rotations} rotations of a {BINS}-bin drive at 16 KiB a segment");
    assert_eq!(counters.rrd_rotations, rotations);
    let segments = runtime::rotate::segments_oldest_first(&file);
    assert_eq!(segments.len() as u64, rotations + 1);
    let mut segments_ranged = 0;
    for segment in &segments {
        rrd(&["verify", "--check-footers", "false"], segment);
        let printed = rrd(&["print", "-vv"], segment);
        for entity in ["world/truth", " - /viewport - "] {
            assert!(
                printed.contains(entity),
                "{}: no `{entity}` (every segment opens with the layout)",
                segment.display()
            );
        }
        // Every anchor ranged in the segment has its series named there.
        let chunks: Vec<&str> = printed.split("\nChunk(").collect();
        let of = |id: u32, component: &str| {
            let entity = format!(" - /ranges/raw/{id} - ");
            chunks.iter().any(|c| c.lines().next().is_some_and(|l| l.contains(&entity)) && c.contains(component))
        };
        let ranged: Vec<u32> = ANCHORS.into_iter().filter(|&id| of(id, "Scalars:scalars")).collect();
        segments_ranged += u64::from(!ranged.is_empty());
        for id in ranged {
            assert!(of(id, "SeriesLines:names"), "{}: anchor {id} ranged, its series not named", segment.display());
        }
    }
    // The last may have begun after the last bin.
    assert!(segments_ranged >= rotations, "{segments_ranged} of {} segments hold ranges", segments.len());
    let _ = std::fs::remove_dir_all(&dir);
}
