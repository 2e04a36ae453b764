//! What the OpenAPI document says of the routes beyond their bodies' types: the error responses
//! the routes share, and the live stream's messages (SSE, no JSON type of their own). The bodies
//! themselves are `swarmstep_proto::api`'s.

use std::borrow::Cow;
use std::collections::BTreeMap;
use swarmstep_proto::api::{SeqEvent, SessionInfo, TickFrame};
use utoipa::openapi::extensions::Extensions;
use utoipa::openapi::schema::{ObjectBuilder, OneOfBuilder, Schema, Type};
use utoipa::openapi::{ContentBuilder, Ref, RefOr, Response, ResponseBuilder};
use utoipa::{IntoResponses, PartialSchema, ToSchema};

/// One error response: `description`, with the `ErrorBody` shape as JSON.
pub fn error_response(description: &str) -> RefOr<Response> {
    let content = ContentBuilder::new()
        .schema(Some(Ref::from_schema_name("ErrorBody")))
        .build();
    RefOr::T(
        ResponseBuilder::new()
            .description(description)
            .content("application/json", content)
            .build(),
    )
}

fn error_responses(list: &[(&str, &str)]) -> BTreeMap<String, RefOr<Response>> {
    list.iter()
        .map(|(status, description)| (status.to_string(), error_response(description)))
        .collect()
}

const BAD_PATH: &str = "A path parameter is not valid UTF-8 (`bad_request`)";
const BAD_PATH_OR_QUERY: &str = "A path parameter is not valid UTF-8, or (on a route with query parameters) a query parameter is unknown or malformed (`bad_request`)";
const BAD_BODY: &str =
    "The body is not JSON (`invalid_json`), or a path parameter is not valid UTF-8 (`bad_request`)";
const NO_SESSION: &str = "No such session (or robot, neuron, file) (`not_found`)";
const BUSY: &str = "The session did not answer between two ticks in time (`busy`), or the server is stopping (`shutting_down`)";

/// The errors of a route that names a session and asks its thread: a bad path or query
/// parameter (400), no such session or part of it (404), no answer in time (503).
pub struct SessionErrors;

impl IntoResponses for SessionErrors {
    fn responses() -> BTreeMap<String, RefOr<Response>> {
        error_responses(&[
            ("400", BAD_PATH_OR_QUERY),
            ("404", NO_SESSION),
            ("503", BUSY),
        ])
    }
}

/// The errors of a route that names a session without asking its thread: 400 and 404.
pub struct LookupErrors;

impl IntoResponses for LookupErrors {
    fn responses() -> BTreeMap<String, RefOr<Response>> {
        error_responses(&[("400", BAD_PATH), ("404", NO_SESSION)])
    }
}

/// The errors of a route that sends a session a JSON body: [`SessionErrors`] and those of the
/// body (not JSON 400, too large 413, not sent as JSON 415, a field wrong 422).
pub struct BodyErrors;

impl IntoResponses for BodyErrors {
    fn responses() -> BTreeMap<String, RefOr<Response>> {
        error_responses(&[
            ("400", BAD_BODY),
            ("404", NO_SESSION),
            (
                "413",
                "The body is larger than the server's limit (`payload_too_large`)",
            ),
            (
                "415",
                "The body is not sent as `Content-Type: application/json` (`unsupported_media_type`)",
            ),
            (
                "422",
                "A field is missing, unknown or of the wrong type, or its value is out of range (`invalid_field`; the message starts with its name)",
            ),
            ("503", BUSY),
        ])
    }
}

/// One message of the live stream as an SSE client reads it: its `event` type, its `data`, and
/// for an `event` its `id` (the sequence number). `data` is JSON for `status` (a session), `tick`
/// (a frame) and `event` (a numbered event), and a count for `lagged`; the JSON's schema is the
/// `contentSchema` of `data` (JSON Schema 2020-12, as OpenAPI 3.1 describes a string's content).
pub struct StreamMessage;

/// The string property `data`, holding JSON of the schema `name`.
fn json_data(name: &str) -> Schema {
    let mut content = Extensions::default();
    content.insert(
        "contentSchema".into(),
        serde_json::json!({"$ref": format!("#/components/schemas/{name}")}),
    );
    ObjectBuilder::new()
        .schema_type(Type::String)
        .content_media_type("application/json")
        .extensions(Some(content))
        .into()
}

fn message(kind: &str, description: &str, data: Schema, with_id: bool) -> Schema {
    let event = ObjectBuilder::new()
        .schema_type(Type::String)
        .enum_values(Some([kind]));
    let mut m = ObjectBuilder::new()
        .description(Some(description))
        .property("event", event)
        .required("event")
        .property("data", data)
        .required("data");
    if with_id {
        let id = ObjectBuilder::new()
            .schema_type(Type::String)
            .pattern(Some("^[0-9]+$"));
        m = m.property("id", id).required("id");
    }
    m.into()
}

impl PartialSchema for StreamMessage {
    fn schema() -> RefOr<Schema> {
        let count = ObjectBuilder::new()
            .schema_type(Type::String)
            .pattern(Some("^[0-9]+$"))
            .into();
        OneOfBuilder::new()
            .item(message(
                "status",
                "The session, on connect and on every change of status",
                json_data(&SessionInfo::name()),
                false,
            ))
            .item(message(
                "tick",
                "A frame: the world and every robot's biases",
                json_data(&TickFrame::name()),
                false,
            ))
            .item(message(
                "event",
                "A numbered event; `id` is its sequence number",
                json_data(&SeqEvent::name()),
                true,
            ))
            .item(message(
                "lagged",
                "How many messages this client was too slow to get",
                count,
                false,
            ))
            .into()
    }
}

impl ToSchema for StreamMessage {
    fn name() -> Cow<'static, str> {
        Cow::Borrowed("StreamMessage")
    }

    fn schemas(schemas: &mut Vec<(String, RefOr<Schema>)>) {
        schemas.push((SessionInfo::name().into(), SessionInfo::schema()));
        SessionInfo::schemas(schemas);
        schemas.push((TickFrame::name().into(), TickFrame::schema()));
        TickFrame::schemas(schemas);
        schemas.push((SeqEvent::name().into(), SeqEvent::schema()));
        SeqEvent::schemas(schemas);
    }
}
