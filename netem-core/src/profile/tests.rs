use super::*;

#[test]
fn presets_are_named_by_round_trip() {
    for (name, one_way) in [
        ("rtt-0", 0),
        ("rtt-200", 100),
        ("rtt-400", 200),
        ("rtt-1000", 500),
    ] {
        let p = RawProfile {
            preset: Some(name.into()),
            ..Default::default()
        }
        .validate("")
        .unwrap();
        assert_eq!(
            p.delay,
            DelaySpec::Constant {
                delay: Duration::from_millis(one_way)
            },
            "{name}"
        );
    }
    let radio = RawProfile {
        preset: Some("radio".into()),
        ..Default::default()
    }
    .validate("")
    .unwrap();
    let DelaySpec::Radio(r) = radio.delay else {
        panic!("radio preset is not radio")
    };
    assert_eq!((r.min_ms * 2.0, r.max_ms * 2.0), (180.0, 550.0));
    let lan = RawProfile {
        preset: Some("lan".into()),
        ..Default::default()
    }
    .validate("")
    .unwrap();
    assert!(matches!(lan.delay, DelaySpec::Normal { .. }));
}

#[test]
fn every_listed_preset_resolves_and_unknown_is_rejected() {
    for p in PRESETS {
        assert!(preset(p).is_some(), "{p}");
    }
    let e = RawProfile {
        preset: Some("rtt-300".into()),
        ..Default::default()
    }
    .validate("link[0].forward")
    .unwrap_err();
    assert_eq!(e.field, "link[0].forward.preset");
    assert!(
        e.message.contains("rtt-400") && e.message.contains("radio"),
        "{e}"
    );
}

#[test]
fn toml_and_json_parse_to_the_same_profile() {
    let t = RawProfile::parse(
        "delay = { kind = \"normal\", mean_ms = 50, jitter_ms = 5, correlation = 0.5 }\nloss = { kind = \"bernoulli\", p = 0.1 }\nrate_kbit = 1000\n",
    )
    .unwrap();
    let j = RawProfile::parse(
        r#"{"delay": {"kind": "normal", "mean_ms": 50, "jitter_ms": 5, "correlation": 0.5}, "loss": {"kind": "bernoulli", "p": 0.1}, "rate_kbit": 1000}"#,
    )
    .unwrap();
    assert_eq!(t, j);
    let p = t.validate("").unwrap();
    assert_eq!(p.loss, LossSpec::Bernoulli { p: 0.1 });
    assert_eq!(p.rate, Some(RateSpec::constant(1e6, DEFAULT_QUEUE_BYTES)));
}

#[test]
fn overrides_apply_on_top_of_a_preset() {
    let p = RawProfile::parse("preset = \"rtt-400\"\nloss = { kind = \"bernoulli\", p = 0.5 }")
        .unwrap()
        .validate("")
        .unwrap();
    assert_eq!(
        p.delay,
        DelaySpec::Constant {
            delay: Duration::from_millis(200)
        }
    );
    assert_eq!(p.loss, LossSpec::Bernoulli { p: 0.5 });
}

#[test]
fn bad_values_name_field_and_allowed_values() {
    let cases = [
        (
            "delay = { kind = \"normal\", mean_ms = 5, jitter_ms = 1, correlation = 1.5 }",
            "delay.correlation",
            "< 1",
        ),
        (
            "loss = { kind = \"bernoulli\", p = -0.1 }",
            "loss.p",
            "0 ≤ p ≤ 1",
        ),
        ("duplicate = 2.0", "duplicate", "0 ≤ p ≤ 1"),
        (
            "delay = { kind = \"uniform\", min_ms = 10, max_ms = 5 }",
            "delay.max_ms",
            "min_ms",
        ),
        ("rate_kbit = 0", "rate_kbit", "1 ≤ kbit/s"),
        (
            "periodic_outage = { period_s = 1, duration_s = 2 }",
            "periodic_outage.duration_s",
            "period_s",
        ),
        (
            "outages = [{ at_s = 1, duration_s = 0 }]",
            "outages[0].duration_s",
            "0 < seconds",
        ),
        (
            "delay = { kind = \"radio\", min_ms = 100, max_ms = 90 }",
            "delay.max_ms",
            "min_ms",
        ),
    ];
    for (text, field, allowed) in cases {
        let e = RawProfile::parse(text).unwrap().validate("x").unwrap_err();
        assert_eq!(e.field, format!("x.{field}"), "{text}");
        assert!(e.message.contains(allowed), "{text}: {e}");
    }
}

#[test]
fn rate_steps_and_traces_parse_in_toml_and_json() {
    let t = RawProfile::parse(
        "rate_steps = [{ at_s = 0.0, kbit = 4000 }, { at_s = 20.0, kbit = 800 }, { at_s = 40.0, kbit = 4000 }]\nqueue_bytes = 20000",
    )
    .unwrap();
    let j = RawProfile::parse(
        r#"{"rate_steps": [{"at_s": 0, "kbit": 4000}, {"at_s": 20, "kbit": 800}, {"at_s": 40, "kbit": 4000}], "queue_bytes": 20000}"#,
    )
    .unwrap();
    assert_eq!(t, j);
    let p = t.validate("").unwrap();
    let r = p.rate.as_ref().unwrap();
    assert_eq!(r.queue_bytes, 20_000);
    let Capacity::Steps(steps) = &r.capacity else {
        panic!("not steps: {r:?}")
    };
    assert_eq!(
        steps
            .iter()
            .map(|s| (s.at.as_secs(), s.bits_per_s))
            .collect::<Vec<_>>(),
        [(0, 4e6), (20, 8e5), (40, 4e6)]
    );
    assert!(
        p.describe()
            .contains("steps 4000@0s, 800@20s, 4000@40s kbit/s queue 20000 B"),
        "{}",
        p.describe()
    );

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cell.up");
    std::fs::write(&path, "5\n10\n10\n").unwrap();
    let p = RawProfile {
        rate_trace: Some(path.clone()),
        ..Default::default()
    }
    .validate("")
    .unwrap();
    let Some(RateSpec {
        capacity: Capacity::Trace(trace),
        ..
    }) = &p.rate
    else {
        panic!("not a trace: {p:?}")
    };
    assert_eq!(
        (trace.len(), trace.period()),
        (3, Duration::from_millis(10))
    );
    assert!(
        p.describe().contains("cell.up (3 opportunities"),
        "{}",
        p.describe()
    );
    // A bad trace names the field, the file and the line.
    std::fs::write(&path, "5\n3\n").unwrap();
    let e = RawProfile {
        rate_trace: Some(path.clone()),
        ..Default::default()
    }
    .validate("link[0].reverse")
    .unwrap_err();
    assert_eq!(e.field, "link[0].reverse.rate_trace");
    assert!(
        e.message.contains("cell.up line 2") && e.message.contains("must not decrease"),
        "{e}"
    );
}

#[test]
fn only_one_capacity_and_steps_in_range() {
    let cases = [
        (
            "rate_kbit = 100\nrate_steps = [{ at_s = 0, kbit = 1 }]",
            "rate_steps",
            "cannot be combined with rate_kbit",
        ),
        (
            "rate_steps = [{ at_s = 0, kbit = 1 }]\nrate_trace = \"x.up\"",
            "rate_trace",
            "cannot be combined with rate_steps; give one of rate_kbit, rate_steps, rate_trace",
        ),
        ("rate_steps = []", "rate_steps", "at least one"),
        (
            "rate_steps = [{ at_s = 1, kbit = 100 }]",
            "rate_steps[0].at_s",
            "must be 0",
        ),
        (
            "rate_steps = [{ at_s = 0, kbit = 100 }, { at_s = 5, kbit = 10 }, { at_s = 5, kbit = 10 }]",
            "rate_steps[2].at_s",
            "must be > rate_steps[1].at_s (5)",
        ),
        (
            "rate_steps = [{ at_s = 0, kbit = 100 }, { at_s = -1, kbit = 10 }]",
            "rate_steps[1].at_s",
            "0 ≤ seconds",
        ),
        (
            "rate_steps = [{ at_s = 0, kbit = 0.5 }]",
            "rate_steps[0].kbit",
            "1 ≤ kbit/s",
        ),
        (
            "rate_trace = \"/nonexistent/cell.up\"",
            "rate_trace",
            "/nonexistent/cell.up",
        ),
    ];
    for (text, field, needle) in cases {
        let e = RawProfile::parse(text).unwrap().validate("x").unwrap_err();
        assert_eq!(e.field, format!("x.{field}"), "{text}: {e}");
        assert!(e.message.contains(needle), "{text}: {e}");
    }
    let e = RawProfile::parse("rate_steps = [{ at_s = 0, kbps = 1 }]")
        .unwrap_err()
        .to_string();
    assert!(e.contains("kbps") && e.contains("kbit"), "{e}");
}

#[test]
fn a_layer_that_sets_the_capacity_replaces_all_of_it() {
    let base = RawProfile::parse("rate_kbit = 1000\nqueue_bytes = 5000").unwrap();
    let over = RawProfile::parse("rate_steps = [{ at_s = 0, kbit = 10 }]").unwrap();
    let p = base.overlay(&over).validate("").unwrap();
    let r = p.rate.unwrap();
    assert!(matches!(r.capacity, Capacity::Steps(_)), "{r:?}");
    assert_eq!(r.queue_bytes, 5000);
    let p = base.overlay(&RawProfile::default()).validate("").unwrap();
    assert_eq!(p.rate, Some(RateSpec::constant(1e6, 5000)));
}

#[test]
fn a_rate_change_takes_exactly_one_capacity() {
    let r = RawRate::parse("rate_kbit = 800").unwrap();
    assert_eq!(
        r.validate("rate", Some(9000)).unwrap(),
        RateSpec::constant(8e5, 9000)
    );
    let r = RawRate::parse(r#"{"rate_steps": [{"at_s": 0, "kbit": 800}], "queue_bytes": 4000}"#)
        .unwrap();
    assert_eq!(r.validate("rate", Some(9000)).unwrap().queue_bytes, 4000);
    let e = RawRate::parse("")
        .unwrap()
        .validate("rate", None)
        .unwrap_err();
    assert!(
        e.to_string()
            .contains("give one of rate_kbit, rate_steps, rate_trace"),
        "{e}"
    );
    let e = RawRate::parse("rate_kbit = 1\nrate_trace = \"t\"")
        .unwrap()
        .validate("rate", None)
        .unwrap_err();
    assert_eq!(e.field, "rate.rate_trace");
    let e = RawRate::parse("delay = 3").unwrap_err().to_string();
    assert!(e.contains("delay") && e.contains("rate_steps"), "{e}");
}

#[test]
fn unknown_kinds_and_fields_list_the_allowed_ones() {
    let e = RawProfile::parse("delay = { kind = \"gaussian\", ms = 1 }")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("gaussian") && e.contains("pareto-normal") && e.contains("radio"),
        "{e}"
    );
    let e = RawProfile::parse("dealy = 3").unwrap_err().to_string();
    assert!(
        e.contains("dealy") && e.contains("delay") && e.contains("rate_kbit"),
        "{e}"
    );
    let e = RawProfile::parse("delay = { kind = \"constant\", msec = 3 }")
        .unwrap_err()
        .to_string();
    assert!(e.contains("msec") && e.contains("`ms`"), "{e}");
    let e = RawProfile::parse("{\"loss\": {\"kind\": \"gilbert\"}}")
        .unwrap_err()
        .to_string();
    assert!(e.contains("gilbert-elliott"), "{e}");
}
