//! Trial logs: round trip, and an exact error for every kind of bad input.

use catheter_twin::log::{ServoRanges, Summary, TrialLog, HEADER};
use catheter_twin::protocol::{generate, ProtocolSet};
use catheter_twin::rig::Twin;

#[test]
fn csv_round_trip_keeps_every_row() {
    let spec = &generate(ProtocolSet::Test, 1, 3)[0];
    let log = Twin::nominal(3).run_trial(spec);
    let text = log.to_csv();
    assert!(text.starts_with(HEADER));
    let back = TrialLog::parse("t.csv", &text).unwrap();
    assert_eq!(back.samples.len(), log.samples.len());
    for (a, b) in log.samples.iter().zip(&back.samples) {
        assert!((a.t_s - b.t_s).abs() <= 5e-4);
        assert!((a.servo1_deg - b.servo1_deg).abs() <= 5e-4 && (a.servo3_deg - b.servo3_deg).abs() <= 5e-4);
        assert!((a.x_mm - b.x_mm).abs() <= 5e-5 && (a.y_mm - b.y_mm).abs() <= 5e-5);
    }
    // Written again, the parsed log gives the same text.
    assert_eq!(back.to_csv(), text);
}

#[test]
fn header_is_optional_and_crlf_is_fine() {
    let a = TrialLog::parse("a.csv", "0,-45,135,40,15,0\n0.1,-44,136,40,15.2,0.1\n").unwrap();
    let b = TrialLog::parse("b.csv", &format!("{HEADER}\r\n0,-45,135,40,15,0\r\n0.1,-44,136,40,15.2,0.1")).unwrap();
    assert_eq!(a, b);
    // A spreadsheet export's byte-order mark is read, not refused.
    let c = TrialLog::parse("c.csv", &format!("\u{feff}{HEADER}\r\n0,-45,135,40,15,0\r\n0.1,-44,136,40,15.2,0.1\r\n")).unwrap();
    assert_eq!(a, c);
}

#[test]
fn every_bad_input_names_file_line_and_column() {
    let h = format!("{HEADER}\n");
    let ok = "0.0,-45,135,40,15,0\n";
    let cases: Vec<(String, &str)> = vec![
        (String::new(), "e.csv:1: empty file: no header and no samples"),
        (h.clone(), "e.csv:1: no samples after the header"),
        (format!("{h}{ok}0.1,-45,135,40,15\n"), "e.csv:3: expected 6 columns (timestamp,Servo1,Servo2,Servo3,X,Y), found 5"),
        (format!("{h}{ok}0.1,-45,135,40,15,0,9\n"), "e.csv:3: expected 6 columns (timestamp,Servo1,Servo2,Servo3,X,Y), found 7"),
        (
            format!("{h}{ok}0.1,-45,135,40,NaN,0\n"),
            "e.csv:3: column 5 (X): no position (a frame the tracker dropped): `catheter check` and `catheter diagnose` read such logs, training and validation need every position",
        ),
        (format!("{h}{ok}0.1,-45,135,NaN,1,0\n"), "e.csv:3: column 4 (Servo3): NaN is not a valid value"),
        (format!("{h}{ok}0.1,-45,135,40,1,inf\n"), "e.csv:3: column 6 (Y): 'inf' is infinite"),
        (format!("{h}{ok}0.1,-45,135,4O,1,2\n"), "e.csv:3: column 4 (Servo3): '4O' is not a number"),
        (format!("{h}{ok}0.1,-45,,40,1,2\n"), "e.csv:3: column 3 (Servo2): empty field"),
        (format!("{h}{ok}0.1,-45,135,4"), "e.csv:3: truncated last line: 4 of 6 columns and no line end (was the file cut off?)"),
        (format!("{h}{ok}0.1,-45,135,40,1,2\n0.05,-45,135,40,1,2\n"), "e.csv:4: column 1 (timestamp): timestamp 0.05 goes backwards: the previous row has 0.1"),
        (format!("{h}{ok}0.0,-45,135,40,1,2\n"), "e.csv:3: column 1 (timestamp): timestamp 0.0 repeats: the previous row has 0"),
        (format!("{h}{ok}0.1,-180,0,40,1,2\n"), "e.csv:3: column 2 (Servo1): -180 deg is outside the servo's range [-175, 85]"),
        (format!("{h}{ok}0.1,-45,270,40,1,2\n"), "e.csv:3: column 3 (Servo2): 270 deg is outside the servo's range [5, 265]"),
        (format!("{h}{ok}0.1,-45,135,95,1,2\n"), "e.csv:3: column 4 (Servo3): 95 deg is outside the servo's range [0, 88]"),
        (format!("{h}{ok}\n0.1,-45,135,40,1,2\n"), "e.csv:3: blank line inside the log"),
        (
            "frame,Servo1,Servo2,Servo3,X,Y\n0,0,180,0,0,0\n".to_string(),
            "e.csv:1: column 1 (frame): unknown column 'frame' in the header (the log's columns: timestamp,Servo1,Servo2,Servo3,X,Y, in any order)",
        ),
        (
            "t,Servo1,Servo2,Servo3,X,x\n0,0,180,0,0,0\n".to_string(),
            "e.csv:1: column 6 (x): 'x' names X again (column 5 is X)",
        ),
        ("t,Servo1,Servo2,Servo3,X\n0,0,180,0,0\n".to_string(), "e.csv:1: the header has no Y column (the log's columns: timestamp,Servo1,Servo2,Servo3,X,Y, in any order)"),
        (
            "Y,X,s3,s2,s1,time\n0,0,0,180,0,0\n0,0,0,180,0,0\n".to_string(),
            "e.csv:3: column 6 (time): timestamp 0 repeats: the previous row has 0",
        ),
    ];
    for (text, want) in cases {
        let e = TrialLog::parse("e.csv", &text).expect_err(want);
        assert_eq!(e.to_string(), want);
    }
}

#[test]
fn a_spreadsheet_header_and_dropped_frames_are_read_leniently() {
    let text = "X [mm],Y [mm],time_s,S1,servo_2,Servo3 (deg)\n15,0,0.0,-45,135,40\n,,0.1,-44,136,40\nNaN,0.3,0.2,-43,137,40\n15.5,0.4,0.4,-42,138,40\n";
    let (log, notes) = TrialLog::parse_lenient("s.csv", text, &ServoRanges::RIG).unwrap();
    assert_eq!(log.samples.len(), 4);
    assert_eq!((log.samples[3].t_s, log.samples[3].servo1_deg, log.samples[3].servo3_deg, log.samples[3].x_mm), (0.4, -42.0, 40.0, 15.5));
    assert!(log.samples[1].x_mm.is_nan() && log.samples[2].y_mm.is_nan(), "a frame without X or Y has neither");
    assert_eq!(notes.dropped, vec![(3, 1), (4, 1)]);
    assert_eq!(notes.columns.as_ref().map(|c| c[2].as_str()), Some("time_s"));
    // The strict reader names the first dropped frame; the summary counts them and the gap.
    let e = TrialLog::parse("s.csv", text).unwrap_err();
    assert_eq!((e.line, e.column, e.column_name.as_deref()), (3, Some(1), Some("X [mm]")));
    let s = Summary::of(&[log]);
    assert_eq!((s.dropped_frames, s.gaps), (2, 1));
    assert_eq!(s.ranges[3], (15.0, 15.5), "ranges skip the missing positions");
}

#[test]
fn summary_counts_and_ranges() {
    let logs: Vec<TrialLog> = generate(ProtocolSet::Test, 3, 5)
        .iter()
        .map({
            let mut t = Twin::nominal(5);
            move |s| t.run_trial(s)
        })
        .collect();
    let s = Summary::of(&logs);
    assert_eq!(s.trials, 3);
    assert_eq!(s.samples, logs.iter().map(|l| l.samples.len()).sum::<usize>());
    assert!((s.interval_s.0 - 0.1).abs() < 1e-9 && s.interval_s.1 < 1e-6);
    assert_eq!(s.uncoupled_rows, 0);
    assert!(s.ranges[3].0 < s.ranges[3].1);
}
