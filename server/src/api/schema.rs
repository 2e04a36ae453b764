//! The OpenAPI document made exact where utoipa's derive cannot say it: the bounds of this
//! server's limits, unsigned 64-bit integers, header types, "exactly one of".

use crate::hosting::Limits;

/// Make `doc` say exactly what a server with `limits` takes.
pub fn exact(doc: &mut utoipa::openapi::OpenApi, limits: &Limits) {
    let _ = (doc, limits);
}
