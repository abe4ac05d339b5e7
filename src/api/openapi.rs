//! `GET /api/openapi.json`: the API described in OpenAPI 3.1.
//!
//! Written by hand beside the router (the routes are few, and the schemas
//! are documented in the README); the integration tests check that every
//! route the server answers is listed here.

use axum::Json;
use serde_json::{json, Value};

fn error_response(description: &str) -> Value {
    json!({"description": description, "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}}})
}

pub async fn document() -> Json<Value> {
    let id = json!({"name": "id", "in": "path", "required": true, "schema": {"type": "integer"}});
    Json(json!({
        "openapi": "3.1.0",
        "info": {"title": "avmfss", "version": env!("CARGO_PKG_VERSION"),
                 "description": "Finite-size-scaling campaigns of the active vertex model"},
        "paths": {
            "/healthz": {"get": {"summary": "Liveness", "responses": {"200": {"description": "ok"}}}},
            "/api/openapi.json": {"get": {"summary": "This document", "responses": {"200": {"description": "OpenAPI"}}}},
            "/api/campaigns": {
                "get": {"summary": "All campaigns with progress",
                        "responses": {"200": {"description": "campaigns", "content": {"application/json": {"schema": {"type": "array", "items": {"$ref": "#/components/schemas/Campaign"}}}}}}},
                "post": {"summary": "Submit a campaign (the same spec again returns the existing one)",
                         "security": [{"bearer": []}],
                         "requestBody": {"required": true, "content": {"application/json": {"schema": {"$ref": "#/components/schemas/CampaignSpec"}}}},
                         "responses": {
                             "201": {"description": "created", "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Submitted"}}}},
                             "200": {"description": "the same spec was submitted before", "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Submitted"}}}},
                             "400": error_response("malformed JSON"),
                             "401": error_response("token missing or wrong"),
                             "409": error_response("the name is taken by another spec"),
                             "413": error_response("body too large"),
                             "422": error_response("a field is invalid; `field` names it")}}
            },
            "/api/campaigns/{id}": {"get": {"summary": "One campaign", "parameters": [id],
                "responses": {"200": {"description": "campaign", "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Campaign"}}}}, "404": error_response("no such campaign")}}},
            "/api/campaigns/{id}/jobs": {"get": {"summary": "The campaign's jobs",
                "parameters": [id, {"name": "state", "in": "query", "required": false, "schema": {"enum": ["queued", "running", "done", "failed"]}}],
                "responses": {"200": {"description": "jobs with parameters, attempts and errors"}, "400": error_response("unknown state"), "404": error_response("no such campaign")}}},
            "/api/campaigns/{id}/cancel": {"post": {"summary": "Stop the campaign's queued jobs", "parameters": [id], "security": [{"bearer": []}],
                "responses": {"200": {"description": "campaign"}, "404": error_response("no such campaign")}}},
            "/api/campaigns/{id}/extend": {"post": {"summary": "Add grid values or seeds; only the new jobs are queued", "parameters": [id], "security": [{"bearer": []}],
                "requestBody": {"required": true, "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Extension"}}}},
                "responses": {"200": {"description": "{id, job_count, added}"}, "404": error_response("no such campaign"), "422": error_response("invalid extension")}}}
        },
        "components": {
            "securitySchemes": {"bearer": {"type": "http", "scheme": "bearer"}},
            "schemas": {
                "Error": {"type": "object", "required": ["error"], "properties": {"error": {"type": "string"}, "field": {"type": "string"}}},
                "Submitted": {"type": "object", "properties": {"id": {"type": "integer"}, "job_count": {"type": "integer"}}},
                "CampaignSpec": {"type": "object", "required": ["name", "grid"], "properties": {
                    "name": {"type": "string"}, "description": {"type": "string"},
                    "grid": {"type": "object", "required": ["p0", "v0", "N", "seeds"], "properties": {
                        "p0": {"type": "array", "items": {"type": "number"}},
                        "v0": {"type": "array", "items": {"type": "number"}},
                        "N": {"type": "array", "items": {"type": "integer"}},
                        "seeds": {"oneOf": [{"type": "integer"}, {"type": "array", "items": {"type": "integer"}}]}}},
                    "model": {"type": "object", "properties": {"lambda_a": {"type": "number"}, "lambda_p": {"type": "number"}, "dr": {"type": "number"}, "t1_threshold": {"type": "number"}, "temperature": {"type": "number"}, "line_tension": {"type": "number"}}},
                    "run": {"type": "object", "properties": {"dt": {"type": "number"}, "integrator": {"enum": ["euler", "heun"]}, "t_equil": {"type": "number"},
                        "t_run": {"oneOf": [{"type": "number"}, {"type": "object", "additionalProperties": {"type": "number"}}]}}},
                    "observe": {"type": "object", "properties": {"k": {"type": "number"}, "displacement": {"enum": ["plain", "cage_relative"]}, "lags_per_decade": {"type": "integer"}, "dt_sample": {"type": "number"}, "t_lag_max": {"type": "number"}, "origin_interval": {"type": "number"}}}}},
                "Extension": {"type": "object", "properties": {
                    "grid": {"type": "object", "properties": {"p0": {"type": "array"}, "v0": {"type": "array"}, "N": {"type": "array"}, "seeds": {"oneOf": [{"type": "integer"}, {"type": "array"}]}}},
                    "t_run": {"type": "object", "additionalProperties": {"type": "number"}}}},
                "Campaign": {"type": "object", "properties": {
                    "id": {"type": "integer"}, "name": {"type": "string"}, "description": {"type": "string"},
                    "state": {"enum": ["running", "done", "cancelled"]},
                    "jobs": {"type": "object", "properties": {"queued": {"type": "integer"}, "running": {"type": "integer"}, "done": {"type": "integer"}, "failed": {"type": "integer"}}},
                    "job_count": {"type": "integer"}, "eta_seconds": {"type": ["number", "null"]},
                    "mean_job_seconds": {"type": ["number", "null"]}, "active_workers": {"type": "integer"},
                    "spec": {"$ref": "#/components/schemas/CampaignSpec"}}}
            }
        }
    }))
}
