//! One policy for every JSON body and every campaign id, whatever the route.

use crate::support::{scratch_dir, Server};

#[test]
fn every_body_route_answers_bad_json_the_same_way() {
    let dir = scratch_dir("policy");
    let server = Server::start(&dir.join("a.db"), &["--workers", "0"]);
    let (status, c) = server.post(
        "/api/campaigns",
        r#"{"name": "p", "grid": {"p0": [3.8], "v0": [0.5], "N": [16], "seeds": 1}}"#,
    );
    assert_eq!(status, 201, "{c}");
    // Each route with a body of the wrong shape and the field it must name,
    // and a body of the right shape (to follow with trailing data).
    let campaign = r#"{"name": "q", "grid": {"p0": [3.8], "v0": [0.5], "N": [16], "seeds": 1}}"#;
    let routes = [
        ("/api/campaigns", r#"{"name": 5}"#, "name", Some(campaign)),
        (
            "/api/campaigns/1/extend",
            r#"{"grid": {"seeds": "x"}}"#,
            "grid.seeds",
            Some("{}"),
        ),
        (
            "/api/workers/lease",
            r#"{"worker": 7}"#,
            "worker",
            Some(r#"{"worker": "w"}"#),
        ),
        (
            "/api/workers/heartbeat",
            r#"{"hash": "h", "token": 1}"#,
            "token",
            Some(r#"{"hash": "h", "token": "t"}"#),
        ),
        (
            "/api/workers/result",
            r#"{"hash": "h", "token": "t", "result": {"spec": 3}}"#,
            "result.spec",
            None,
        ),
        (
            "/api/workers/fail",
            r#"{"hash": "h", "token": "t", "error": [1]}"#,
            "error",
            Some(r#"{"hash": "h", "token": "t", "error": "e"}"#),
        ),
        (
            "/api/workers/checkpoint",
            r#"{"hash": "h", "token": "t", "checkpoint": 5}"#,
            "checkpoint",
            None,
        ),
    ];
    // A field inside the job spec of a result is named in full.
    let (status, body) = server.post(
        "/api/workers/result",
        r#"{"hash": "h", "token": "t", "result": {"spec": {"N": 16, "v0": 0.1, "p0": 3.8, "seed": 1, "dt": "a"}}}"#,
    );
    assert_eq!(
        (status, body["field"].as_str()),
        (422, Some("result.spec.dt")),
        "{body}"
    );
    // A name given twice is refused, naming it.
    let (status, body) = server.post(
        "/api/campaigns",
        r#"{"name": "d", "name": "e", "grid": {"p0": [3.8], "v0": [0.5], "N": [16], "seeds": 1}}"#,
    );
    assert_eq!(
        (status, body["field"].as_str()),
        (422, Some("name")),
        "{body}"
    );
    // The table above is every route the document says takes a body.
    let (_, doc) = server.get("/api/openapi.json");
    let mut with_body: Vec<String> = Vec::new();
    for (path, item) in doc["paths"].as_object().unwrap() {
        for op in item.as_object().unwrap().values() {
            if op.get("requestBody").is_some() {
                with_body.push(path.replace("{id}", "1"));
            }
        }
    }
    let mut tested: Vec<String> = routes.iter().map(|r| r.0.to_string()).collect();
    with_body.sort();
    tested.sort();
    assert_eq!(
        with_body, tested,
        "routes with a body, in the document and here"
    );
    // One byte over each route's limit: results carry snapshots.
    let over = |limit: usize| format!("{{\"pad\": \"{}\"}}", "x".repeat(limit));
    for (route, wrong, field, right) in routes {
        // Not JSON is a 400 before any shape is looked at; JSON that is not
        // an object is a wrong shape, a 422.
        let (status, body) = server.post(route, "{} x");
        assert_eq!(
            (status, body["field"].as_str()),
            (400, Some("body")),
            "{route}: {body}"
        );
        let (status, body) = server.post(route, "[]");
        assert_eq!(status, 422, "{route} array: {body}");
        let (status, body) = server.post(route, "this is not json");
        assert_eq!(
            (status, body["field"].as_str()),
            (400, Some("body")),
            "{route}: {body}"
        );
        if let Some(right) = right {
            let (status, body) = server.post(route, &format!("{right} {{}}"));
            assert_eq!(
                (status, body["field"].as_str()),
                (400, Some("body")),
                "{route} trailing: {body}"
            );
            assert!(
                body["error"].as_str().unwrap().contains("trailing"),
                "{route}: {body}"
            );
        }
        let (status, body) = server.post(route, wrong);
        assert_eq!(
            (status, body["field"].as_str()),
            (422, Some(field)),
            "{route}: {body}"
        );
        let (status, body) = server.post(route, r#"{"surprise": 1}"#);
        assert_eq!(status, 422, "{route} unknown field: {body}");
        let limit = if route == "/api/workers/result" || route == "/api/workers/checkpoint" {
            avmfss::api::RESULT_BODY_LIMIT
        } else {
            avmfss::api::BODY_LIMIT
        };
        let (status, body) = server.post(route, &over(limit));
        assert_eq!(status, 413, "{route} too large: {body}");
        assert!(
            body["error"].as_str().unwrap().contains(&limit.to_string()),
            "{route}: {body}"
        );
    }
    // Every route of the document that names a campaign, by every method.
    let mut id_routes = 0;
    for (path, item) in doc["paths"].as_object().unwrap() {
        if !path.contains("{id}") {
            continue;
        }
        let mut route = path.replace("{id}", "x").replace("{name}", "tau");
        if path.ends_with("/curves") {
            route = path.replace("{id}", "1.5") + "?p0=1&v0=1&N=16";
        }
        for method in item.as_object().unwrap().keys() {
            let (status, body) = match method.as_str() {
                "get" => server.get(&route),
                "post" => server.post(&route, "{}"),
                other => panic!("{other} {path}: a method this test does not send"),
            };
            assert_eq!(
                (status, body["field"].as_str()),
                (400, Some("id")),
                "{method} {route}: {body}"
            );
            id_routes += 1;
        }
    }
    assert!(id_routes >= 10, "only {id_routes} routes name a campaign");
}
