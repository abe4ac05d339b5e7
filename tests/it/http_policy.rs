//! One policy for every JSON body and every campaign id, whatever the route.

use crate::server::{scratch_dir, Server};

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
    ];
    let big = format!("{{\"pad\": \"{}\"}}", "x".repeat(1 << 20));
    for (route, wrong, field, right) in routes {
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
        let (status, body) = server.post(route, &big);
        assert_eq!(status, 413, "{route} too large: {body}");
        assert!(
            body["error"].as_str().unwrap().contains("1048576"),
            "{route}: {body}"
        );
    }
    for route in [
        "/api/campaigns/x",
        "/api/campaigns/x/jobs",
        "/api/campaigns/x/statepoints",
        "/api/campaigns/x/lengths",
        "/api/campaigns/x/fits",
        "/api/campaigns/x/mct",
        "/api/campaigns/1.5/curves?p0=1&v0=1&N=16",
        "/campaigns/x",
    ] {
        let (status, body) = server.get(route);
        assert_eq!(
            (status, body["field"].as_str()),
            (400, Some("id")),
            "{route}: {body}"
        );
    }
}
