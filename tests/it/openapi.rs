//! The OpenAPI document against the router: every route the server answers
//! is in the document, with its methods, and nothing else is.

use std::collections::BTreeSet;

use crate::support::{scratch_dir, Server};

/// The paths of the router's table, read from its `Debug` form (axum
/// prints the table; nothing else in it is a quoted string starting `/`).
fn router_paths() -> BTreeSet<String> {
    let debug = format!("{:?}", avmfss::api::router());
    let mut paths = BTreeSet::new();
    for piece in debug.split('"').skip(1).step_by(2) {
        // axum's own catch-all behind the fallback is not a route.
        if piece.starts_with('/') && !piece.contains("__private__axum") {
            paths.insert(piece.to_string());
        }
    }
    paths
}

/// A concrete request path for a templated one.
fn concrete(path: &str) -> String {
    path.replace("{id}", "1").replace("{name}", "tau")
}

#[test]
fn the_document_lists_every_route_of_the_router_with_its_methods() {
    let paths = router_paths();
    // The parse sees the table at all: the routes every user knows are in it.
    for known in ["/healthz", "/api/campaigns", "/api/workers/result", "/"] {
        assert!(paths.contains(known), "{known} not read from {paths:?}");
    }
    let dir = scratch_dir("openapi");
    let server = Server::start(&dir.join("a.db"), &["--workers", "0"]);
    let (status, doc) = server.get("/api/openapi.json");
    assert_eq!(status, 200);
    assert_eq!(doc["openapi"], "3.1.0");
    let documented: BTreeSet<String> = doc["paths"].as_object().unwrap().keys().cloned().collect();
    assert_eq!(paths, documented, "router paths against document paths");
    let agent: ureq::Agent = ureq::Agent::config_builder()
        .http_status_as_error(false)
        .build()
        .into();
    for path in &paths {
        // A method no route takes: axum answers 405 and lists the methods
        // the route has, from the router itself.
        let response = agent
            .put(format!("{}{}", server.base, concrete(path)))
            .send("")
            .expect("PUT answered");
        assert_eq!(response.status().as_u16(), 405, "PUT {path}");
        let allow = response
            .headers()
            .get("allow")
            .and_then(|v| v.to_str().ok())
            .unwrap_or_default()
            .to_lowercase();
        let answered: BTreeSet<String> = allow
            .split(',')
            .map(|m| m.trim().to_string())
            .filter(|m| !m.is_empty() && m != "head")
            .collect();
        let listed: BTreeSet<String> = doc["paths"][path]
            .as_object()
            .unwrap()
            .keys()
            .cloned()
            .collect();
        assert_eq!(answered, listed, "methods of {path}");
    }
    // Operation ids are unique (OpenAPI requires it; clients are generated from them).
    let mut ids: Vec<String> = doc["paths"]
        .as_object()
        .unwrap()
        .values()
        .flat_map(|item| item.as_object().unwrap().values())
        .map(|op| op["operationId"].as_str().unwrap().to_string())
        .collect();
    let count = ids.len();
    ids.sort();
    ids.dedup();
    assert_eq!(ids.len(), count, "operation ids repeat: {ids:?}");
    // The readable page lists every route, and the icon is there.
    let mut page = agent
        .get(format!("{}/api/docs", server.base))
        .call()
        .unwrap();
    assert_eq!(page.status().as_u16(), 200);
    let html = page.body_mut().read_to_string().unwrap();
    for path in &paths {
        assert!(
            html.contains(&format!("<code>{path}</code>")),
            "{path} missing from /api/docs"
        );
    }
    for schema in doc["components"]["schemas"].as_object().unwrap().keys() {
        assert!(
            html.contains(&format!("id=\"schema-{schema}\"")),
            "{schema} missing from /api/docs"
        );
    }
    let icon = agent
        .get(format!("{}/favicon.ico", server.base))
        .call()
        .unwrap();
    assert_eq!(icon.status().as_u16(), 200);
    assert_eq!(icon.headers()["content-type"], "image/svg+xml");
}

/// A value of a declared parameter's type that the route accepts.
fn sample(parameter: &serde_json::Value) -> String {
    let kind = &parameter["schema"]["type"];
    let kinds: Vec<&str> = match kind {
        serde_json::Value::Array(list) => list.iter().filter_map(|v| v.as_str()).collect(),
        other => other.as_str().into_iter().collect(),
    };
    match (parameter["name"].as_str().unwrap(), kinds.as_slice()) {
        ("format", _) => "csv".into(),
        ("state", _) => "queued".into(),
        (_, k) if k.contains(&"boolean") => "false".into(),
        (_, k) if k.contains(&"integer") => "16".into(),
        (_, k) if k.contains(&"number") => "3.8".into(),
        _ => "x".into(),
    }
}

/// Every parameter sits where the router reads it: path parameters are in
/// the path template and nowhere else; each declared query parameter is
/// taken by its route, a required one is needed, an undeclared one (on
/// every route alike) is a 400 that names it.
#[test]
fn every_declared_parameter_is_where_the_router_reads_it() {
    let dir = scratch_dir("openapi-params");
    let server = Server::start(&dir.join("a.db"), &["--workers", "0"]);
    let (status, c) = server.post(
        "/api/campaigns",
        r#"{"name": "p", "grid": {"p0": [3.8], "v0": [0.5], "N": [16], "seeds": 1}}"#,
    );
    assert_eq!(status, 201, "{c}");
    let doc = &*avmfss::api::openapi::DOCUMENT;
    let agent: ureq::Agent = ureq::Agent::config_builder()
        .http_status_as_error(false)
        .build()
        .into();
    let call = |method: &str, url: String| -> (u16, serde_json::Value) {
        let mut response = match method {
            "get" => agent.get(&url).call(),
            "post" => agent.post(&url).send(""),
            other => panic!("no {other} routes expected"),
        }
        .expect("answered");
        let status = response.status().as_u16();
        let text = response.body_mut().read_to_string().unwrap_or_default();
        (status, serde_json::from_str(&text).unwrap_or_default())
    };
    let mut queried = 0;
    // Every route can answer 400 (an undeclared query parameter, below) and
    // every one that needs the token 401: the document must say so.
    let mut undocumented = Vec::new();
    for (path, item) in doc["paths"].as_object().unwrap() {
        for (method, op) in item.as_object().unwrap() {
            if !op["responses"]["400"]["description"]
                .as_str()
                .is_some_and(|d| d.contains("query"))
            {
                undocumented.push(format!("{method} {path}: 400 for a query parameter"));
            }
            if op.get("security").is_some() && op["responses"].get("401").is_none() {
                undocumented.push(format!("{method} {path}: 401"));
            }
            let parameters = op["parameters"].as_array().cloned().unwrap_or_default();
            let in_path: BTreeSet<&str> = parameters
                .iter()
                .filter(|p| p["in"] == "path")
                .map(|p| p["name"].as_str().unwrap())
                .collect();
            let template: BTreeSet<&str> = path
                .split('{')
                .skip(1)
                .map(|piece| piece.split('}').next().unwrap())
                .collect();
            assert_eq!(in_path, template, "{method} {path}: path parameters");
            for p in parameters.iter().filter(|p| p["in"] == "path") {
                assert_eq!(p["required"], true, "{method} {path}: {p}");
            }
            let url = |query: &str| format!("{}{}{query}", server.base, concrete(path));
            let (status, body) = call(method, url("?foo=bar"));
            assert_eq!(
                (status, body["field"].as_str()),
                (400, Some("query")),
                "{method} {path}?foo=bar: {body}"
            );
            assert!(body["error"].as_str().unwrap().contains("'foo'"), "{body}");
            let query: Vec<&serde_json::Value> =
                parameters.iter().filter(|p| p["in"] == "query").collect();
            let required: Vec<String> = query
                .iter()
                .filter(|p| p["required"] == true)
                .map(|p| format!("{}={}", p["name"].as_str().unwrap(), sample(p)))
                .collect();
            for p in &query {
                let name = p["name"].as_str().unwrap();
                let mut pairs = required.clone();
                if p["required"] != true {
                    pairs.push(format!("{name}={}", sample(p)));
                }
                let (status, body) = call(method, url(&format!("?{}", pairs.join("&"))));
                assert!(
                    !(status == 400 && body["field"] == "query"),
                    "{method} {path}: the declared '{name}' is refused: {body}"
                );
                if p["required"] == true {
                    let others: Vec<&String> = required
                        .iter()
                        .filter(|r| !r.starts_with(&format!("{name}=")))
                        .collect();
                    let joined: Vec<&str> = others.iter().map(|s| s.as_str()).collect();
                    let (status, body) = call(method, url(&format!("?{}", joined.join("&"))));
                    assert_eq!(status, 400, "{method} {path} without '{name}': {body}");
                }
                queried += 1;
            }
        }
    }
    // The listing by name, the dry runs, the tables' formats, the curves' state point, ...
    assert!(queried >= 12, "{queried} query parameters tried");
    assert!(
        undocumented.is_empty(),
        "answers the document does not list: {undocumented:#?}"
    );
}

#[test]
fn the_documented_defaults_are_the_codes() {
    // The document's defaults are derived from the code, except the run
    // section's, which are written out (see job::sections): check those.
    // (t_run's is in the section's description: a generic field's own
    // attributes are lost by the derive).
    let doc = &*avmfss::api::openapi::DOCUMENT;
    let job = &doc["components"]["schemas"]["JobSpec"];
    let fields = &job["properties"];
    let mut code = serde_json::to_value(avmfss::job::JobSpec::new(16, 0.1, 3.8, 0)).unwrap();
    code["t_run"] = serde_json::Value::Null;
    let mut checked = 0;
    for (field, value) in code.as_object().unwrap() {
        if value.is_null() || ["N", "v0", "p0", "seed"].contains(&field.as_str()) {
            continue;
        }
        assert_eq!(&fields[field]["default"], value, "default of {field}");
        checked += 1;
    }
    assert!(checked >= 15, "{checked} defaults checked");
    // One flat object, as the parser reads it: the state point required,
    // nothing unknown allowed.
    assert_eq!(job["additionalProperties"], false);
    let mut required: Vec<&str> = job["required"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    required.sort();
    assert_eq!(required, ["N", "p0", "seed", "v0"]);
}
