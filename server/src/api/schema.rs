//! The OpenAPI document made exact where utoipa's derive cannot say it: the bounds of this
//! server's limits, unsigned 64-bit integers, header types, "exactly one of".
//!
//! *Invariant*: every bound written here is the one the handlers enforce (the same constants
//! and limits), so a request the document allows is one the server takes, save for what only
//! the scenario's validation can judge (a robot inside the arena, …), which answers 422.

use crate::hosting::{Limits, MAX_TICK};
use serde_json::{Value, json};

/// Make `doc` (the document as JSON) say exactly what a server with `limits` takes.
pub fn exact(doc: &mut Value, limits: &Limits) {
    unsigned(doc);
    let bound = |doc: &mut Value, pointer: &str, min: Option<u64>, max: u64| {
        if let Some(Value::Object(s)) = doc.pointer_mut(pointer) {
            if let Some(min) = min {
                s.insert("minimum".into(), json!(min));
            }
            s.insert("maximum".into(), json!(max));
        } else {
            debug_assert!(false, "no schema at {pointer}");
        }
    };
    let schemas = "/components/schemas";
    bound(
        doc,
        &format!("{schemas}/StepRequest/properties/ticks"),
        Some(1),
        limits.max_step_ticks,
    );
    bound(
        doc,
        &format!("{schemas}/RunRequest/properties/max_ticks"),
        None,
        MAX_TICK,
    );
    bound(
        doc,
        &format!("{schemas}/SignalRequest/properties/at_tick"),
        None,
        MAX_TICK,
    );
    bound(
        doc,
        &format!("{schemas}/RemoteOptions/properties/timeout_ms"),
        Some(1),
        super::sessions::MAX_TIMEOUT_MS,
    );
    // `until`: exactly one of `{"rewards": N}`, `{"ticks": N}` (at most the horizon), or
    // `"division_of_labour"`; an object with both keys, or with another, is no `Until`.
    if let Some(Value::Array(variants)) = doc.pointer_mut(&format!("{schemas}/Until/oneOf")) {
        for v in variants.iter_mut() {
            if v.get("type") == Some(&json!("object")) {
                v["additionalProperties"] = json!(false);
                if let Some(Value::Object(t)) = v.pointer_mut("/properties/ticks") {
                    t.insert("maximum".into(), json!(MAX_TICK));
                }
            }
        }
    }
    // `POST /v1/sessions`: exactly one of `preset` and `config` (one at least, not both; said
    // without a top-level `oneOf`, which would read as a union of object types).
    if let Some(Value::Object(s)) = doc.pointer_mut(&format!("{schemas}/CreateSession")) {
        s.insert(
            "anyOf".into(),
            json!([{"required": ["preset"]}, {"required": ["config"]}]),
        );
        s.insert("not".into(), json!({"required": ["preset", "config"]}));
        // Either is given as a value: `"config": null` is no config.
        if let Some(Value::Object(p)) = s.get_mut("properties") {
            if let Some(config) = p.get_mut("config") {
                *config = json!({"$ref": "#/components/schemas/ScenarioConfig"});
            }
            if let Some(Value::Object(preset)) = p.get_mut("preset") {
                preset.insert("type".into(), json!("string"));
            }
        }
    }
    // `PATCH /v1/sessions/{id}`: `pace` must be given (a number, or `null` for unpaced).
    if let Some(Value::Object(s)) = doc.pointer_mut(&format!("{schemas}/SessionPatch")) {
        s.insert("required".into(), json!(["pace"]));
    }
    // The scenario config: names as the validation takes them, a chain of two colours at
    // least, and a shipped scenario as the example (a valid custom config to start from).
    let name = json!("^[A-Za-z0-9_-]{1,64}$");
    for pointer in [
        "RobotStart/properties/id",
        "Target/properties/colour",
        "ScenarioConfig/properties/chain/items",
    ] {
        if let Some(Value::Object(s)) = doc.pointer_mut(&format!("{schemas}/{pointer}")) {
            s.insert("pattern".into(), name.clone());
        }
    }
    if let Some(Value::Object(s)) =
        doc.pointer_mut(&format!("{schemas}/ScenarioConfig/properties/chain"))
    {
        s.insert("minItems".into(), json!(2));
    }
    if let (Some(Value::Object(s)), Some(example)) = (
        doc.pointer_mut(&format!("{schemas}/ScenarioConfig")),
        crate::presets::get("paper-sim1").and_then(|c| serde_json::to_value(c).ok()),
    ) {
        s.insert("example".into(), example);
    }
    // `Last-Event-ID` is a header, a string: the decimal sequence number of an event.
    if let Some(Value::Array(params)) =
        doc.pointer_mut("/paths/~1v1~1sessions~1{id}~1stream/get/parameters")
    {
        for p in params.iter_mut() {
            if p["name"] == "Last-Event-ID" {
                p["schema"] = json!({"type": "string", "pattern": "^[0-9]{1,19}$"});
            }
        }
    }
}

/// utoipa writes a `u64` as `int64` with `minimum: 0`, whose maximum is 2⁶³−1 (and a `u32`
/// as `int32`, 2³¹−1); the server takes every `u64` (`u32`), so say so.
fn unsigned(v: &mut Value) {
    match v {
        Value::Object(m) => {
            if m.get("format") == Some(&json!("int64")) && m.get("minimum") == Some(&json!(0)) {
                m.insert("format".into(), json!("uint64"));
                m.entry("maximum").or_insert(json!(u64::MAX));
            }
            if m.get("format") == Some(&json!("int32")) && m.get("minimum") == Some(&json!(0)) {
                m.insert("format".into(), json!("uint32"));
                m.entry("maximum").or_insert(json!(u32::MAX));
            }
            m.values_mut().for_each(unsigned);
        }
        Value::Array(a) => a.iter_mut().for_each(unsigned),
        _ => {}
    }
}
