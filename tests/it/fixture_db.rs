//! A database written by the previous release (`tests/fixtures/previous-release.db`,
//! made by the campaign beside it) opens with this build, and its campaign
//! analyses to the same tables as that release served them: every column
//! it had, byte for byte, and no other column but those added since
//! (`ADDED`), except where a rule changed on purpose (`renewed`).

use std::time::{Duration, Instant};

use crate::support::{scratch_dir, Server};

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures");

/// Columns this release added to the tables, each with what it must hold.
const ADDED: &[&str] = &["flag_codes", "v_g_err"];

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
    let (old_header, mut old_rows) = read(expected);
    renewed(file, &old_header, &mut old_rows);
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

/// The previous release's rows as this one's rules have them: a ratio
/// `xi_s / xi_d` built from an undetermined length (no error, or one as
/// large as itself) is undetermined too, its interval dropped and the
/// reason added to the row's flags.
fn renewed(file: &str, header: &[String], rows: &mut [Vec<String>]) {
    if file != "lengths.csv" {
        return;
    }
    let at = |name: &str| header.iter().position(|h| h == name).unwrap();
    let number = |cell: &str| cell.parse::<f64>().ok();
    for row in rows.iter_mut() {
        let determined = |value: &str, error: &str| matches!((number(&row[at(value)]), number(&row[at(error)])), (Some(v), Some(e)) if e < v.abs());
        let reference = row[at("v0")] == row[at("reference_v0")];
        let has_ratio = !row[at("xi_ratio")].is_empty();
        if has_ratio
            && !reference
            && !(determined("xi_d", "xi_d_err") && determined("xi_s", "xi_s_err"))
        {
            for column in ["xi_ratio_err", "xi_ratio_lo", "xi_ratio_hi"] {
                row[at(column)].clear();
            }
            let flags = &mut row[at("flags")];
            let reason = "xi_s / xi_d: undetermined, built from an undetermined length";
            *flags = if flags.is_empty() {
                reason.to_string()
            } else {
                format!("{flags}; {reason}")
            };
        }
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
            // z gained its flags since (none here: there is no z).
            let mut got: serde_json::Value = serde_json::from_str(&got).unwrap();
            for row in got.as_array_mut().unwrap() {
                let z = row["z"].as_object_mut().unwrap();
                for added in ["flags", "flag_codes"] {
                    assert_eq!(z.remove(added), Some(serde_json::json!("")), "{file}");
                }
            }
            let expected: serde_json::Value = serde_json::from_str(&expected).unwrap();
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
