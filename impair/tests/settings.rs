//! Settings validation (the error names the field), TOML and command-line parsing, and the
//! planner's properties that need no network.

use clap::Parser;
use rsm_impair::{
    Direction, DirectionFilter, ImpairArgs, ImpairError, ImpairSettings, Impairment, MAX_DELAY_NS,
    Planner, Relay, RelayConfig,
};

fn field_of(r: Result<(), ImpairError>) -> String {
    match r {
        Err(ImpairError::InvalidSetting { field, .. }) => field,
        other => panic!("expected an invalid setting, got {other:?}"),
    }
}

/// Every probability outside [0, 1] (negative, above 1, NaN, infinite) and every delay
/// over the limit is refused, naming its field with its direction.
#[test]
fn invalid_settings_name_the_field() {
    type Setter = fn(&mut Impairment, f64);
    let probabilities: [(&str, Setter); 5] = [
        ("drop", |i, p| i.drop = p),
        ("duplicate", |i, p| i.duplicate = p),
        ("reorder", |i, p| i.reorder = p),
        ("delay", |i, p| i.delay = p),
        ("corrupt", |i, p| i.corrupt = p),
    ];
    for (name, set) in probabilities {
        for bad in [-0.01, 1.000_001, f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            for (direction, prefix) in [
                (Direction::ToBoard, "to_board"),
                (Direction::ToHost, "to_host"),
            ] {
                let mut s = ImpairSettings::default();
                let imp = match direction {
                    Direction::ToBoard => &mut s.to_board,
                    Direction::ToHost => &mut s.to_host,
                };
                set(imp, bad);
                assert_eq!(field_of(s.validate()), format!("{prefix}.{name}"), "{bad}");
            }
        }
        for good in [0.0, 0.5, 1.0] {
            let mut s = ImpairSettings::default();
            set(&mut s.to_board, good);
            assert!(s.validate().is_ok(), "{name} = {good}");
        }
    }
    let mut s = ImpairSettings::default();
    s.to_host.delay_ns = MAX_DELAY_NS + 1;
    assert_eq!(field_of(s.validate()), "to_host.delay_ns");
    let mut s = ImpairSettings::default();
    s.to_board.delay_ns = MAX_DELAY_NS;
    assert!(s.validate().is_ok());
    s.to_board.jitter_ns = 1;
    assert_eq!(field_of(s.validate()), "to_board.jitter_ns");
    s.to_board.jitter_ns = u64::MAX;
    assert_eq!(field_of(s.validate()), "to_board.jitter_ns");
    let s = ImpairSettings {
        queue_capacity: 0,
        ..ImpairSettings::default()
    };
    assert_eq!(field_of(s.validate()), "queue_capacity");
    let s = ImpairSettings {
        hold_timeout_ns: MAX_DELAY_NS + 1,
        ..ImpairSettings::default()
    };
    assert_eq!(field_of(s.validate()), "hold_timeout_ns");

    // The relay refuses to bind with invalid settings.
    let mut s = ImpairSettings::default();
    s.to_board.drop = 2.0;
    let addr = "127.0.0.1:0".parse().expect("addr");
    let err = Relay::bind(RelayConfig::new(addr, addr, s)).expect_err("refused");
    assert_eq!(err.field(), Some("to_board.drop"));
    assert!(err.to_string().contains("to_board.drop"), "{err}");
}

/// TOML settings deserialise (missing fields take their defaults), unknown fields and bad
/// values are refused naming the field.
#[test]
fn settings_from_toml() {
    let s = ImpairSettings::from_toml(
        "seed = 7\nqueue_capacity = 64\n[to_board]\ndrop = 0.25\ndelay = 1.0\ndelay_ns = 1500\n[to_host]\ncorrupt = 0.5\n",
    )
    .expect("parses");
    assert_eq!(s.seed, 7);
    assert_eq!(s.queue_capacity, 64);
    assert_eq!(s.to_board.drop, 0.25);
    assert_eq!(s.to_board.delay_ns, 1500);
    assert_eq!(s.to_board.corrupt, 0.0);
    assert_eq!(s.to_host.corrupt, 0.5);
    assert_eq!(s.hold_timeout_ns, ImpairSettings::default().hold_timeout_ns);

    let e = ImpairSettings::from_toml("[to_host]\nreorder = 1.5\n").expect_err("refused");
    assert_eq!(e.field(), Some("to_host.reorder"));
    let e = ImpairSettings::from_toml("[to_host]\nreorder = nan\n").expect_err("refused");
    assert_eq!(e.field(), Some("to_host.reorder"));
    let e = ImpairSettings::from_toml("[to_board]\ndorp = 0.1\n").expect_err("refused");
    assert!(
        matches!(e, ImpairError::Parse(ref m) if m.contains("dorp")),
        "{e}"
    );
    let e = ImpairSettings::from_toml("[to_board]\ndelay_ns = -1\n").expect_err("refused");
    assert!(matches!(e, ImpairError::Parse(_)), "{e}");
}

fn args(extra: &[&str]) -> Result<ImpairArgs, clap::Error> {
    let mut v = vec![
        "impair",
        "--listen",
        "127.0.0.1:9000",
        "--forward",
        "127.0.0.1:9001",
    ];
    v.extend_from_slice(extra);
    ImpairArgs::try_parse_from(v)
}

/// The command line maps onto the settings (one impairment, a direction filter); bad
/// values are refused naming the flag.
#[test]
fn command_line_maps_and_validates() {
    let a = args(&[
        "--drop",
        "0.1",
        "--duplicate",
        "0.2",
        "--reorder",
        "0.3",
        "--delay",
        "0.4",
        "--delay-ns",
        "1000",
        "--jitter-ns",
        "500",
        "--corrupt",
        "0.05",
        "--seed",
        "42",
        "--direction",
        "to-board",
        "--duration-s",
        "1.5",
    ])
    .expect("parses");
    let c = a.to_config().expect("valid");
    let want = Impairment {
        drop: 0.1,
        duplicate: 0.2,
        reorder: 0.3,
        delay: 0.4,
        delay_ns: 1000,
        jitter_ns: 500,
        corrupt: 0.05,
    };
    assert_eq!(c.settings.to_board, want);
    assert_eq!(c.settings.to_host, Impairment::NONE);
    assert_eq!(c.settings.seed, 42);
    assert_eq!(c.max_duration, Some(std::time::Duration::from_millis(1500)));
    assert_eq!(c.event_log_capacity, 0);
    assert_eq!(
        c.settings,
        ImpairSettings::uniform(42, want, DirectionFilter::ToBoard)
    );

    let c = args(&["--corrupt", "1", "--direction", "to-host"])
        .expect("parses")
        .to_config()
        .expect("valid");
    assert_eq!(c.settings.to_board, Impairment::NONE);
    assert_eq!(c.settings.to_host.corrupt, 1.0);

    for (flag, value, field) in [
        ("--drop", "1.5", "--drop"),
        ("--duplicate", "-0.5", "--duplicate"),
        ("--reorder", "NaN", "--reorder"),
        ("--delay", "inf", "--delay"),
        ("--corrupt", "2", "--corrupt"),
        ("--delay-ns", "60000000001", "--delay-ns"),
        ("--duration-s", "0", "--duration-s"),
        ("--duration-s", "nan", "--duration-s"),
        ("--queue-capacity", "0", "--queue-capacity"),
    ] {
        let e = args(&[flag, value])
            .expect("parses")
            .to_config()
            .expect_err("refused");
        assert_eq!(e.field(), Some(field), "{flag} {value}: {e}");
    }
    // Not a number at all: clap refuses it.
    assert!(args(&["--drop", "lots"]).is_err());
    assert!(args(&["--direction", "sideways"]).is_err());
    // A settings file replaces the impairment flags.
    assert!(args(&["--settings", "x.toml", "--drop", "0.1"]).is_err());
}

/// A settings file is read, and `--seed` overrides its seed.
#[test]
fn command_line_reads_a_settings_file() {
    let path = std::env::temp_dir().join(format!("rsm-impair-{}.toml", std::process::id()));
    std::fs::write(&path, "seed = 3\n[to_host]\nduplicate = 0.5\n").expect("write");
    let p = path.to_string_lossy().to_string();
    let c = args(&["--settings", &p])
        .expect("parses")
        .to_config()
        .expect("valid");
    assert_eq!(c.settings.seed, 3);
    assert_eq!(c.settings.to_host.duplicate, 0.5);
    let c = args(&["--settings", &p, "--seed", "9"])
        .expect("parses")
        .to_config()
        .expect("valid");
    assert_eq!(c.settings.seed, 9);
    std::fs::write(&path, "[to_host]\nduplicate = 5\n").expect("write");
    let e = args(&["--settings", &p])
        .expect("parses")
        .to_config()
        .expect_err("refused");
    assert_eq!(e.field(), Some("to_host.duplicate"));
    std::fs::remove_file(&path).expect("remove");
}

/// Probability 1 always fires and 0 never; the decision of datagram `i` does not depend on
/// the datagrams before it (a planner jumped to `i` by `draws` agrees with one that got
/// there in order), and the directions draw from different streams.
#[test]
fn planner_decisions_depend_on_seed_direction_and_index_only() {
    let imp = Impairment {
        drop: 0.3,
        duplicate: 0.3,
        reorder: 0.3,
        delay: 0.3,
        delay_ns: 10,
        jitter_ns: 1000,
        corrupt: 0.3,
    };
    let s = ImpairSettings::uniform(11, imp, DirectionFilter::Both);
    let mut sequential = Planner::new(&s, Direction::ToBoard);
    let mut fresh = Planner::new(&s, Direction::ToBoard);
    let mut seq_draws = Vec::new();
    for i in 0..500u64 {
        seq_draws.push(sequential.draws(i));
    }
    for i in (0..500u64).rev() {
        assert_eq!(fresh.draws(i), seq_draws[i as usize], "index {i}");
    }
    let mut to_host = Planner::new(&s, Direction::ToHost);
    let host_draws: Vec<_> = (0..500u64).map(|i| to_host.draws(i)).collect();
    assert_ne!(seq_draws, host_draws);
    // Rates near the probabilities (Binomial(500, 0.3): sd 10.2; 6 sd).
    let drops = seq_draws.iter().filter(|d| d.drop).count();
    assert!((89..=211).contains(&drops), "{drops}");
    let extra_max = seq_draws.iter().map(|d| d.delay_ns).max().unwrap_or(0);
    let extra_min = seq_draws.iter().map(|d| d.delay_ns).min().unwrap_or(0);
    assert!(
        extra_min >= 10 && extra_max <= 1010,
        "{extra_min}..{extra_max}"
    );
    assert!(extra_max - extra_min > 900, "the jitter spans its range");

    let always = Impairment {
        drop: 1.0,
        ..Impairment::NONE
    };
    let mut p = Planner::new(
        &ImpairSettings::uniform(5, always, DirectionFilter::Both),
        Direction::ToHost,
    );
    assert!((0..1000).all(|_| p.plan(100).dropped));
    let mut p = Planner::new(
        &ImpairSettings::uniform(5, Impairment::NONE, DirectionFilter::Both),
        Direction::ToHost,
    );
    assert!((0..1000).all(|_| {
        let e = p.plan(100);
        !(e.dropped || e.duplicated || e.reordered || e.delayed || e.corrupted)
    }));
    // Reorder at 1: every other datagram is held (never two in a row).
    let mut p = Planner::new(
        &ImpairSettings::uniform(
            5,
            Impairment {
                reorder: 1.0,
                ..Impairment::NONE
            },
            DirectionFilter::Both,
        ),
        Direction::ToBoard,
    );
    let held: Vec<bool> = (0..10).map(|_| p.plan(10).reordered).collect();
    assert_eq!(
        held,
        [
            true, false, true, false, true, false, true, false, true, false
        ]
    );
    // Corruption stays inside the datagram; an empty one is never corrupted.
    let mut p = Planner::new(
        &ImpairSettings::uniform(
            5,
            Impairment {
                corrupt: 1.0,
                ..Impairment::NONE
            },
            DirectionFilter::Both,
        ),
        Direction::ToBoard,
    );
    for len in [1usize, 2, 3, 7, 2048] {
        for _ in 0..200 {
            let e = p.plan(len);
            assert!(e.corrupted && usize::from(e.corrupt_byte) < len && e.corrupt_bit < 8);
        }
    }
    assert!(!p.plan(0).corrupted);
}
