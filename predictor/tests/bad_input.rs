//! The shipped predictor against bad input: a NaN in the history, an empty
//! or misshapen BEV, weights of the wrong shape or none at all. Each is a
//! clear error, never a panic, and [`Fallback`] then plans with CTRA and
//! counts it.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: failed setup should panic"
)]

use candle_core::{Device, Tensor};
use predictor::features::{HISTORY_STEPS, STEP_S};
use predictor::{Card, Fallback, Kind, Learned, LoadError};
use vehicle_control::PlanarState;
use vehicle_control::bev::Bev;
use vehicle_control::history::StateSample;
use vehicle_control::history::{CommandInput, HistorySample, PredictorInput};
use vehicle_control::predictor::{Ctra, Horizon, PredictError, Predictor};
use vehicle_control::vehicle::VehicleParams;

/// Turning left at 8 m/s for the last 2 s.
fn turning() -> PredictorInput {
    let samples = (0..HISTORY_STEPS)
        .map(|k| {
            let t = -STEP_S * (HISTORY_STEPS - 1 - k) as f64;
            let yaw = 0.2 * t;
            HistorySample {
                t,
                state: PlanarState {
                    x: 40.0 * yaw.sin(),
                    y: 40.0 * (1.0 - yaw.cos()),
                    yaw,
                    speed: 8.0,
                },
                command: Some(CommandInput {
                    steering: 0.15,
                    throttle: 0.2,
                    brake: 0.0,
                    reverse: false,
                }),
            }
        })
        .collect();
    PredictorInput {
        anchor: StateSample {
            stamp: protocol::VehicleStamp::from_nanos(9_000_000_000),
            world: PlanarState {
                x: 0.0,
                y: 0.0,
                yaw: 0.0,
                speed: 8.0,
            },
        },
        samples,
    }
}

fn road_bev() -> Bev {
    let size = 256;
    let mut ground = vec![0u8; size * size];
    // A 7 m carriageway straight ahead.
    for row in 0..size {
        for col in 100..156 {
            ground[row * size + col] = 1;
        }
    }
    Bev {
        size,
        ground,
        non_ground: vec![0; size * size],
    }
}

fn shipped(kind: Kind) -> Learned {
    Learned::load(&predictor::shipped(kind)).expect("the shipped weights load")
}

#[test]
fn the_shipped_models_predict_finite_trajectories() {
    for kind in Kind::ALL {
        let mut model = shipped(kind);
        let t = model
            .predict(&turning(), Some(&road_bev()), &Horizon::default())
            .unwrap();
        assert_eq!(t.len(), model.card().model.modes, "{kind:?}");
        let sum: f64 = t.iter().map(|m| m.probability).sum();
        assert!((sum - 1.0).abs() < 1e-9, "{kind:?}: {sum}");
        for m in &t {
            assert_eq!(m.points.len(), 21);
            assert!(m.points.iter().all(|p| p.x.is_finite() && p.y.is_finite()));
        }
    }
}

#[test]
fn a_nan_in_the_history_is_named() {
    let mut input = turning();
    input.samples[7].state.yaw = f64::NAN;
    let e = shipped(Kind::Mc)
        .predict(&input, Some(&road_bev()), &Horizon::default())
        .unwrap_err();
    assert!(matches!(e, PredictError::Input(_)), "{e:?}");
    let text = e.to_string();
    assert!(
        text.contains("history sample 7") && text.contains("yaw"),
        "{text}"
    );
}

#[test]
fn an_empty_or_missing_bev_is_named() {
    let mut mc = shipped(Kind::Mc);
    let e = mc
        .predict(&turning(), Some(&Bev::empty()), &Horizon::default())
        .unwrap_err();
    assert!(e.to_string().contains("the BEV is 0 × 0"), "{e}");
    let e = mc
        .predict(&turning(), None, &Horizon::default())
        .unwrap_err();
    assert!(e.to_string().contains("needs a BEV"), "{e}");
    let odd = Bev {
        size: 100,
        ground: vec![0; 100 * 100],
        non_ground: vec![0; 100 * 100],
    };
    assert!(
        mc.predict(&turning(), Some(&odd), &Horizon::default())
            .is_err()
    );
    // M reads no BEV: it predicts without one.
    assert!(
        shipped(Kind::M)
            .predict(&turning(), None, &Horizon::default())
            .is_ok()
    );
}

#[test]
fn a_horizon_past_two_seconds_is_refused() {
    let long = Horizon::new(
        std::time::Duration::from_secs(3),
        std::time::Duration::from_millis(100),
    )
    .unwrap();
    let e = shipped(Kind::M)
        .predict(&turning(), None, &long)
        .unwrap_err();
    assert!(e.to_string().contains("horizon"), "{e}");
}

#[test]
fn weights_of_the_wrong_shape_or_none_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    // The MC card beside tensors of the wrong shape.
    let weights = dir.path().join("mc.safetensors");
    let card = std::fs::read_to_string(Card::path(&predictor::shipped(Kind::Mc))).unwrap();
    std::fs::write(Card::path(&weights), &card).unwrap();
    let mut tensors =
        candle_core::safetensors::load(predictor::shipped(Kind::Mc), &Device::Cpu).unwrap();
    tensors.insert(
        "decoder.out.weight".into(),
        Tensor::zeros((3, 3), candle_core::DType::F32, &Device::Cpu).unwrap(),
    );
    candle_core::safetensors::save(&tensors, &weights).unwrap();
    let e = Learned::load(&weights).unwrap_err();
    assert!(matches!(e, LoadError::Weights { .. }), "{e:?}");
    assert!(e.to_string().contains("decoder.out"), "{e}");
    // The M weights under an MC card: tensors missing.
    std::fs::copy(predictor::shipped(Kind::M), &weights).unwrap();
    let e = Learned::load(&weights).unwrap_err();
    assert!(e.to_string().contains("do not fit a Mc model"), "{e}");
    // Not a safetensors file at all.
    std::fs::write(&weights, b"not weights").unwrap();
    assert!(matches!(
        Learned::load(&weights).unwrap_err(),
        LoadError::Weights { .. }
    ));
    // No file, no card.
    let e = Learned::load(&dir.path().join("none.safetensors")).unwrap_err();
    assert!(e.to_string().contains("none.toml"), "{e}");
    std::fs::remove_file(&weights).unwrap();
    let e = Learned::load(&weights).unwrap_err();
    assert!(matches!(e, LoadError::Read { .. }), "{e:?}");
}

#[test]
fn the_fallback_plans_with_ctra_and_counts_it() {
    let mc = shipped(Kind::Mc);
    let modes = mc.card().model.modes;
    let mut fallback = Fallback::new(mc, Ctra::for_vehicle(&VehicleParams::default()));
    let notices = fallback.notices();
    let horizon = Horizon::default();
    // A good input: the model's N modes.
    let ok = fallback
        .predict(&turning(), Some(&road_bev()), &horizon)
        .unwrap();
    assert_eq!(ok.len(), modes);
    assert_eq!(notices.count(), 0);
    // No BEV: CTRA's one trajectory, counted, with the reason.
    let planned = fallback.predict(&turning(), None, &horizon).unwrap();
    let ctra = Ctra::for_vehicle(&VehicleParams::default())
        .predict(&turning(), None, &horizon)
        .unwrap();
    assert_eq!(planned, ctra);
    assert_eq!(notices.count(), 1);
    assert!(notices.last_reason().unwrap().contains("needs a BEV"));
}
