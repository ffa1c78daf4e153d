//! PROTOCOL.md is the protocol's golden file: every message it shows is read into these types
//! and written back to the same JSON, every message of the protocol is shown there, and every
//! error code is listed.

use catheter_wire::{ClientMsg, ErrorCode, ServerMsg};
use serde_json::Value;
use std::collections::BTreeSet;

fn doc() -> String {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../bridge/PROTOCOL.md");
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// Every JSON message in the doc: the fenced `json` blocks whose text is one message, and the
/// inline code spans that start with `{"op"`.
fn examples(doc: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    let mut block: Option<(usize, String)> = None;
    for (i, line) in doc.lines().enumerate() {
        let t = line.trim();
        match &mut block {
            Some((at, text)) if t == "```" => {
                if text.trim_start().starts_with("{\"op\"") {
                    out.push((*at, text.clone()));
                }
                block = None;
            }
            Some((_, text)) => text.push_str(t),
            None if t == "```json" => block = Some((i + 1, String::new())),
            None => {
                let mut rest = line;
                while let Some(k) = rest.find("`{\"op\"") {
                    let span = &rest[k + 1..];
                    let end = span.find('`').unwrap_or_else(|| panic!("PROTOCOL.md:{}: an unclosed code span", i + 1));
                    out.push((i + 1, span[..end].to_string()));
                    rest = &span[end + 1..];
                }
            }
        }
    }
    out
}

/// JSON values equal, numbers compared as numbers (the doc may write `5` where serde writes
/// `5.0`).
fn same(a: &Value, b: &Value) -> bool {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => x.as_f64() == y.as_f64(),
        (Value::Array(x), Value::Array(y)) => x.len() == y.len() && x.iter().zip(y).all(|(p, q)| same(p, q)),
        (Value::Object(x), Value::Object(y)) => x.len() == y.len() && x.iter().all(|(k, v)| y.get(k).is_some_and(|w| same(v, w))),
        _ => a == b,
    }
}

/// Read `text` as a client's or the bridge's message; what it writes back.
fn read(text: &str) -> Result<(&'static str, String, Value), catheter_wire::UnreadableMessage> {
    if let Ok(m) = catheter_wire::parse(text) {
        let op = serde_json::to_value(&m).unwrap()["op"].as_str().unwrap().to_string();
        return Ok(("client", op, serde_json::to_value(m).unwrap()));
    }
    let m = ServerMsg::from_json(text)?;
    let v = serde_json::to_value(&m).unwrap();
    Ok(("server", v["op"].as_str().unwrap().to_string(), v))
}

/// Every object inside `v` (and `v`) with an extra field, one at a time.
fn with_an_extra_field(v: &Value) -> Vec<Value> {
    fn walk(v: &Value, path: &mut Vec<Step>, out: &mut Vec<Vec<Step>>) {
        match v {
            Value::Object(o) => {
                out.push(path.clone());
                for (k, w) in o {
                    path.push(Step::Key(k.clone()));
                    walk(w, path, out);
                    path.pop();
                }
            }
            Value::Array(a) => {
                for (i, w) in a.iter().enumerate() {
                    path.push(Step::Index(i));
                    walk(w, path, out);
                    path.pop();
                }
            }
            _ => {}
        }
    }
    #[derive(Clone)]
    enum Step {
        Key(String),
        Index(usize),
    }
    let mut paths = Vec::new();
    walk(v, &mut Vec::new(), &mut paths);
    paths
        .into_iter()
        .map(|p| {
            let mut w = v.clone();
            let mut at = &mut w;
            for s in p {
                at = match s {
                    Step::Key(k) => at.get_mut(&k).unwrap(),
                    Step::Index(i) => at.get_mut(i).unwrap(),
                };
            }
            at.as_object_mut().unwrap().insert("not_in_the_protocol".into(), Value::Bool(true));
            w
        })
        .collect()
}

#[test]
fn every_message_the_doc_shows_is_read_into_the_types_and_written_back_the_same() {
    let doc = doc();
    let ex = examples(&doc);
    assert!(ex.len() >= 21, "only {} examples found in PROTOCOL.md", ex.len());
    let (mut client, mut server) = (BTreeSet::new(), BTreeSet::new());
    for (line, text) in &ex {
        let shown: Value = serde_json::from_str(text).unwrap_or_else(|e| panic!("PROTOCOL.md:{line}: not JSON ({e}): {text}"));
        let (side, op, back) = read(text).unwrap_or_else(|e| panic!("PROTOCOL.md:{line}: {e}"));
        assert!(same(&shown, &back), "PROTOCOL.md:{line}: the types write it back otherwise:\n  doc:   {shown}\n  types: {back}");
        for bad in with_an_extra_field(&shown) {
            assert!(read(&bad.to_string()).is_err(), "PROTOCOL.md:{line}: an unknown field was not refused: {bad}");
        }
        if side == "client" {
            client.insert(op);
        } else {
            server.insert(op);
        }
    }
    let want_client: BTreeSet<String> = ["auth", "command", "estop", "arm", "first_move", "record", "collect", "ping", "stats"].map(String::from).into();
    let want_server: BTreeSet<String> =
        ["hello", "authed", "state", "ack", "estopped", "armed", "collect", "recording", "pong", "first_moved", "stats", "rows", "error"]
            .map(String::from)
            .into();
    assert_eq!(client, want_client, "the client messages PROTOCOL.md shows");
    assert_eq!(server, want_server, "the bridge's messages PROTOCOL.md shows");
}

#[test]
fn the_doc_lists_every_error_code_and_no_other() {
    let doc = doc();
    let table = doc.split("### Error codes").nth(1).expect("PROTOCOL.md has an Error codes section");
    let listed: BTreeSet<String> =
        table.lines().skip_while(|l| !l.starts_with('|')).take_while(|l| l.starts_with('|')).filter_map(|l| l.split('`').nth(1).map(String::from)).collect();
    let codes: BTreeSet<String> = ErrorCode::ALL.iter().map(|c| c.as_str().to_string()).collect();
    assert_eq!(listed, codes);
    for c in ErrorCode::ALL {
        assert_eq!(serde_json::from_value::<ErrorCode>(Value::String(c.as_str().into())).unwrap(), c);
    }
}

#[test]
fn the_ops_both_ways_are_told_apart_by_their_fields() {
    // `collect` is a client's request and the bridge's answer: each side reads its own.
    assert_eq!(catheter_wire::parse(r#"{"op":"collect","on":true}"#), Ok(ClientMsg::Collect { on: true }));
    assert!(catheter_wire::parse(r#"{"op":"collect","on":true,"collect_step_deg":60,"window_s":0.1}"#).is_err());
    assert!(ServerMsg::from_json(r#"{"op":"collect","on":true}"#).is_err());
}
