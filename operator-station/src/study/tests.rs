use std::time::Duration;

use protocol::session::Endpoints;
use protocol::{ControlMode, Id};
use station_core::cohort::Cohort;
use station_core::station::EchoSource;

use super::*;
use crate::session::Driver;

fn options(out: &Path) -> StudyOptions {
    StudyOptions {
        participant: "P2".into(),
        out: out.to_owned(),
        seed: 1,
        radio: false,
        predictor: "mc".into(),
        training_runs: 3,
        relay: "127.0.0.1:1".into(),
        relay_link: None,
        run_time_limit: Duration::from_secs(60),
        session: SessionOptions {
            road: None,
            lane: 0,
            vehicle_id: Id::new("car1").unwrap(),
            station_id: Id::new("station1").unwrap(),
            endpoints: Endpoints::default(),
            driver: Driver::Simulated {
                participant: Cohort::default_cohort().participants[1].clone(),
                seed: 1,
                window: None,
            },
            mode: ControlMode::Dc,
            laps: None,
            time_limit: Duration::from_secs(1),
            status: false,
            record: None,
            foxglove: None,
            priority: realtime::Priority::Normal,
            echo: EchoSource::State,
            run_start: None,
            handover: None,
        },
    }
}

#[test]
fn the_participant_is_never_told_the_delay_or_the_framework() {
    for task in paper_tasks("mc", true)
        .into_iter()
        .chain(training_tasks("mc"))
    {
        for scored in [Some((4, 2)), None] {
            let next = Next {
                task: task.clone(),
                scored,
                number: (4, 33),
            };
            let m = LapMetrics {
                completed: false,
                ..LapMetrics::default()
            };
            for text in [before_run(&next), after_run(&next, &m)] {
                for secret in ["ms", "DC", "PTGC", "mc", "radio", "delay"] {
                    assert!(!text.contains(secret), "{text:?} says {secret:?}");
                }
            }
        }
    }
}

#[test]
fn a_run_driven_again_is_recorded_beside_its_first_try() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("recordings")).unwrap();
    let first = recording_path(dir.path(), "run05-ptgc-600ms-rep2");
    assert!(first.ends_with("recordings/run05-ptgc-600ms-rep2.mcap"));
    std::fs::write(&first, b"cut short").unwrap();
    let second = recording_path(dir.path(), "run05-ptgc-600ms-rep2");
    assert!(second.ends_with("recordings/run05-ptgc-600ms-rep2-2.mcap"));
}

#[test]
fn a_directory_of_another_session_is_refused_by_what_differs() {
    let dir = tempfile::tempdir().unwrap();
    let mut ours = options(dir.path());
    let mut state = SessionState::load_or_create(dir.path(), &ours).unwrap();
    state.training_done = 2;
    state.save(dir.path()).unwrap();
    assert_eq!(
        SessionState::load_or_create(dir.path(), &ours)
            .unwrap()
            .training_done,
        2,
        "resumed where it stopped"
    );
    ours.participant = "P3".into();
    ours.seed = 9;
    let e = SessionState::load_or_create(dir.path(), &ours)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("participant \"P2\" (now \"P3\")") && e.contains("seed 1 (now 9)"),
        "{e}"
    );
    std::fs::write(dir.path().join(state::FILE), "participant = 3\n").unwrap();
    let e = SessionState::load_or_create(dir.path(), &options(dir.path()))
        .unwrap_err()
        .to_string();
    assert!(e.contains("not a study session's state"), "{e}");
}

#[test]
fn a_run_is_a_row_of_runs_csv_and_says_its_task_in_the_recording() {
    let dir = tempfile::tempdir().unwrap();
    let options = options(dir.path());
    let task = Cell::ptgc("mc", TaskDelay::Constant(800));
    let m = LapMetrics {
        completed: true,
        tct: 60.0,
        d2c: 250.0,
        se: 3.0,
        distance: 600.0,
        lap_fraction: 1.0,
        mean_speed: 10.0,
        ..LapMetrics::default()
    };
    let row = row(&options, &task, 3, &m);
    assert_eq!(
        (row.participant.as_str(), row.repetition, row.valid),
        ("P2", 3, true)
    );
    assert_eq!(Cell::of(&row), task);
    let next = Next {
        task,
        scored: Some((7, 3)),
        number: (7, 33),
    };
    let entries = metadata(&options, &next);
    for (key, value) in [
        ("participant", "P2"),
        ("control", "ptgc"),
        ("predictor", "mc"),
        ("delay_ms", "800"),
        ("repetition", "3"),
        ("order", "7"),
    ] {
        assert!(
            entries.contains(&(key.to_owned(), value.to_owned())),
            "{key}={value} in {entries:?}"
        );
    }
    assert_eq!(next.stem(), "run07-ptgc-800ms-rep3");
}
