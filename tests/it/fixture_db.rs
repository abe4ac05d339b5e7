//! A database written by the previous release (`tests/fixtures/previous-release.db`,
//! made by the campaign beside it) opens with this build, and its campaign
//! analyses to the same tables as that release served them: every column
//! it had, byte for byte, and no other column but those added since
//! (`ADDED`).

use std::time::{Duration, Instant};

use crate::support::{scratch_dir, Server};

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures");

/// Columns this release added to the tables, each with what it must hold.
const ADDED: &[&str] = &["flag_codes"];

/// `got` holds `expected`'s columns in the same order with the same cells,
/// byte for byte, and otherwise only `ADDED` columns; a `flag_codes` cell
/// is empty exactly where the row's `flags` is.
fn same_columns(file: &str, got: &str, expected: &str) {
    let read = |text: &str| -> (Vec<String>, Vec<Vec<String>>) {
        let mut reader = csv::Reader::from_reader(text.as_bytes());
        let header = reader.headers().unwrap().iter().map(String::from).collect();
        let rows = reader
            .records()
            .map(|r| r.unwrap().iter().map(String::from).collect())
            .collect();
        (header, rows)
    };
    let (old_header, old_rows) = read(expected);
    let (new_header, new_rows) = read(got);
    let kept: Vec<&String> = new_header
        .iter()
        .filter(|h| !ADDED.contains(&h.as_str()))
        .collect();
    assert_eq!(
        kept,
        old_header.iter().collect::<Vec<_>>(),
        "{file}: columns"
    );
    assert_eq!(new_rows.len(), old_rows.len(), "{file}: rows");
    let at = |name: &str| new_header.iter().position(|h| h == name);
    for (new, old) in new_rows.iter().zip(&old_rows) {
        let kept: Vec<&String> = new
            .iter()
            .zip(&new_header)
            .filter(|(_, h)| !ADDED.contains(&h.as_str()))
            .map(|(c, _)| c)
            .collect();
        assert_eq!(
            kept,
            old.iter().collect::<Vec<_>>(),
            "{file}: a row differs"
        );
        if let (Some(codes), Some(flags)) = (at("flag_codes"), at("flags")) {
            assert_eq!(
                new[codes].is_empty(),
                new[flags].is_empty(),
                "{file}: {new:?}"
            );
        }
    }
    // The same bytes where nothing was added.
    if new_header.len() == old_header.len() {
        assert_eq!(got, expected, "{file} differs from the previous release's");
    }
}

/// A table, asked for again while the first analysis is being built (503).
fn table(server: &Server, route: &str) -> String {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let (status, text) = server.get_text(&format!("/api/campaigns/1/{route}"));
        if status == 200 {
            return text;
        }
        assert_eq!(status, 503, "{route}: {text}");
        assert!(Instant::now() < deadline, "{route}: no analysis in time");
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn a_database_of_the_previous_release_opens_and_analyses_to_the_same_tables() {
    let dir = scratch_dir("fixture-db");
    let db = dir.join("previous-release.db");
    std::fs::copy(format!("{FIXTURES}/previous-release.db"), &db).unwrap();
    let server = Server::start(&db, &["--workers", "0"]);
    let (status, campaign) = server.get("/api/campaigns/1");
    assert_eq!(status, 200, "{campaign}");
    assert_eq!(campaign["name"], "previous-release");
    assert_eq!(campaign["jobs"]["done"], 24, "{campaign}");
    let (status, jobs) = server.get("/api/campaigns/1/jobs?state=done&limit=5");
    assert_eq!(status, 200);
    assert_eq!(jobs.as_array().unwrap().len(), 5);
    for (file, route) in [
        ("statepoints.csv", "statepoints?format=csv"),
        ("lengths.csv", "lengths?format=csv"),
        ("fits.csv", "fits?format=csv"),
        ("mct.json", "mct"),
        ("curves.csv", "curves?p0=3.8&v0=0.35&N=64&format=csv"),
    ] {
        let expected =
            std::fs::read_to_string(format!("{FIXTURES}/previous-release/{file}")).unwrap();
        assert!(
            expected.lines().count() >= 2 || file.ends_with(".json"),
            "{file}"
        );
        let got = table(&server, route);
        if file.ends_with(".csv") {
            same_columns(file, &got, &expected);
        } else {
            assert_eq!(got, expected, "{file} differs from the previous release's");
        }
    }
    // Done once its analysis holds every result.
    let (_, campaign) = server.get("/api/campaigns/1");
    assert_eq!(campaign["state"], "done", "{campaign}");
    assert_eq!(campaign["results_analysed"], 24, "{campaign}");
    // The lengths are numbers, not empty cells: the collapse itself is
    // compared, not only its absence.
    let lengths =
        std::fs::read_to_string(format!("{FIXTURES}/previous-release/lengths.csv")).unwrap();
    assert!(
        lengths.lines().nth(2).unwrap().starts_with("3.8,0.45,0.0"),
        "{lengths}"
    );
}
