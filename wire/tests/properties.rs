//! Properties of the protocol's reading, over generated inputs (a fixed seed: the same cases
//! on every run).

use catheter_wire::*;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

fn config(cases: u32) -> Config {
    Config { cases, rng_seed: RngSeed::Fixed(9), failure_persistence: None, ..Config::default() }
}

/// Valid messages to damage.
const SEEDS: [&str; 5] = [
    r#"{"op":"command","seq":1,"servo1":-40.5,"servo3":10}"#,
    r#"{"op":"auth","token":"x","role":"observe"}"#,
    r#"{"op":"record","on":true}"#,
    r#"{"op":"ping","t":1}"#,
    r#"{"op":"collect","on":false}"#,
];

/// A byte replaced, removed or inserted at a position (taken modulo the length).
#[derive(Clone, Debug)]
enum Edit {
    Set(usize, u8),
    Remove(usize),
    Insert(usize, u8),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        (any::<usize>(), any::<u8>()).prop_map(|(k, b)| Edit::Set(k, b)),
        any::<usize>().prop_map(Edit::Remove),
        (any::<usize>(), any::<u8>()).prop_map(|(k, b)| Edit::Insert(k, b)),
    ]
}

fn finite() -> impl Strategy<Value = f64> {
    prop_oneof![-1e6..1e6f64, Just(0.0), Just(-0.0), Just(f64::MAX), Just(f64::MIN_POSITIVE)]
}

fn client_msg() -> impl Strategy<Value = ClientMsg> {
    let role = prop_oneof![Just(Role::Control), Just(Role::Observe)];
    prop_oneof![
        ("[ -~]{0,40}", role).prop_map(|(token, role)| ClientMsg::Auth { token, role }),
        (any::<u64>(), finite(), finite()).prop_map(|(seq, servo1, servo3)| ClientMsg::Command { seq, servo1, servo3 }),
        Just(ClientMsg::Estop),
        Just(ClientMsg::Arm),
        Just(ClientMsg::FirstMove),
        any::<bool>().prop_map(|on| ClientMsg::Record { on }),
        any::<bool>().prop_map(|on| ClientMsg::Collect { on }),
        finite().prop_map(|t| ClientMsg::Ping { t }),
        Just(ClientMsg::Stats),
    ]
}

fn opt<T: std::fmt::Debug + Clone>(s: impl Strategy<Value = T>) -> impl Strategy<Value = Option<T>> {
    proptest::option::of(s)
}

fn state() -> impl Strategy<Value = State> {
    let mode = prop_oneof![Just(Mode::Idle), Just(Mode::Armed), Just(Mode::DeadmanHold), Just(Mode::SafePose), Just(Mode::Estop)];
    let health = prop_oneof![Just(TrackerHealth::Ok), Just(TrackerHealth::Stale), Just(TrackerHealth::Missing)];
    let tip = (finite(), finite(), finite(), opt(0.0..=1.0f64), opt(0.0..1.0f64)).prop_map(|(t_s, x_mm, y_mm, confidence, latency_s)| TipSample {
        t_s,
        x_mm,
        y_mm,
        confidence,
        latency_s,
    });
    let first = (any::<[i16; 3]>(), any::<bool>()).prop_map(|(t, last)| FirstMove {
        targets_deg: t.map(|d| f64::from(d) / 8.0),
        from: if last { FirstMoveFrom::LastWritten } else { FirstMoveFrom::SafePose },
    });
    let limit =
        (1..=3u8, 0..24u8, finite(), finite()).prop_map(|(servo, channel, target_deg, actual_deg)| BoardLimit { servo, channel, target_deg, actual_deg });
    let status = (0.0..100.0f64, opt(0.0..1.0f64), opt(0.0..=1.0f64), opt("[a-z_]{0,10}"), opt("[ -~]{0,30}"), any::<bool>())
        .prop_map(|(fps, latency_s, confidence, why_not, problem, view)| TrackerStatus { fps, latency_s, confidence, why_not, problem, view });
    let rec = ("[a-z0-9/._-]{1,30}", any::<u64>(), opt(finite())).prop_map(|(file, rows, t0_s)| Recording { file, rows, t0_s });
    (
        (any::<u64>(), finite(), mode, opt(any::<[i16; 3]>()), opt((finite(), finite())), opt(any::<[Option<i16>; 3]>()), opt(tip), health),
        (opt(finite()), any::<u64>(), any::<bool>(), opt("[ -~]{0,30}"), opt(proptest::collection::vec(limit, 0..3)), opt(first), any::<[bool; 3]>()),
        (finite(), 0..100usize, opt(any::<u64>()), opt(finite()), opt(rec), opt("[ -~]{0,30}"), status),
    )
        .prop_map(|(a, b, c)| State {
            seq: a.0,
            t_s: a.1,
            safety: a.2,
            targets_deg: a.3.map(|t| t.map(f64::from)),
            goal_deg: a.4.map(|(x, y)| [x, y]),
            actual_deg: a.5.map(|t| t.map(|v| v.map(f64::from))),
            tip: a.6,
            tracker: a.7,
            tracker_age_s: b.0,
            tracker_rejected: b.1,
            tracker_status: c.6,
            board: if b.2 { BoardLink::Ok } else { BoardLink::Disconnected },
            board_problem: b.3.clone(),
            board_refusal: b.3,
            board_limit: b.4,
            first_move: b.5,
            stopping: b.6[0],
            collecting: b.6[1],
            controller: b.6[2],
            step_limit_deg: c.0,
            observers: c.1,
            last_seq: c.2,
            written_t_s: c.3,
            recording: c.4,
            record_error: c.5,
        })
}

proptest! {
    #![proptest_config(config(10_000))]

    /// Damaged text is read or refused with a code, never a panic; a command read has finite
    /// angles.
    #[test]
    fn damaged_text_is_read_or_refused_never_a_panic(seed in 0..SEEDS.len(), edits in proptest::collection::vec(edit(), 1..7)) {
        let mut b = SEEDS[seed].as_bytes().to_vec();
        for e in edits {
            match e {
                Edit::Set(k, x) if !b.is_empty() => { let n = b.len(); b[k % n] = x; }
                Edit::Remove(k) if !b.is_empty() => { let n = b.len(); b.remove(k % n); }
                Edit::Insert(k, x) => { let n = b.len() + 1; b.insert(k % n, x); }
                _ => {}
            }
        }
        match parse(&String::from_utf8_lossy(&b)) {
            Ok(ClientMsg::Command { servo1, servo3, .. }) => prop_assert!(servo1.is_finite() && servo3.is_finite()),
            Ok(_) => {}
            Err(e) => prop_assert!(!e.message.is_empty()),
        }
    }
}

proptest! {
    #![proptest_config(config(2_000))]

    /// Whatever a client sends is read back as sent.
    #[test]
    fn a_client_message_reads_back_as_sent(m in client_msg()) {
        prop_assert_eq!(parse(&m.to_json()), Ok(m));
    }

    /// Whatever state the bridge writes, its clients read back exactly, floats to the bit.
    #[test]
    fn a_state_reads_back_as_written(s in state()) {
        let m = ServerMsg::State(s);
        prop_assert_eq!(ServerMsg::from_json(&m.to_json()), Ok(m));
    }

    /// An unknown field anywhere at the top of a state is refused, not dropped.
    #[test]
    fn a_state_with_a_field_it_does_not_know_is_refused(s in state(), key in "[a-z_]{1,12}") {
        let mut v = serde_json::to_value(ServerMsg::State(s)).unwrap();
        let o = v.as_object_mut().unwrap();
        prop_assume!(!o.contains_key(&key));
        o.insert(key, serde_json::Value::Bool(true));
        prop_assert!(ServerMsg::from_json(&v.to_string()).is_err());
    }
}
