//! The T1 transition, one edge at a time.

use avmfss_sim::t1::{apply_t1s, T1Rule, T1Scratch};
use avmfss_sim::{initial_mesh, JobStreams, Mesh};

use crate::support::simulation;

/// The edges (a, b, cell in which b follows a) of a mesh.
fn edges(mesh: &Mesh) -> Vec<(u32, u32, usize)> {
    let mut out = Vec::new();
    for (c, vs) in mesh.cells.iter().enumerate() {
        for k in 0..vs.len() {
            let (a, b) = (vs[k], vs[(k + 1) % vs.len()]);
            if a < b {
                out.push((a, b, c));
            }
        }
    }
    out
}

fn cells_of_edge(mesh: &Mesh, a: u32, b: u32) -> Vec<usize> {
    (0..mesh.cell_count())
        .filter(|&c| mesh.cells[c].contains(&a) && mesh.cells[c].contains(&b))
        .collect()
}

/// Moves `b` to within `length` of `a` along the edge.
fn shorten_edge(mesh: &mut Mesh, a: u32, b: u32, length: f64) {
    let pa = mesh.positions[a as usize];
    let d = mesh.torus.delta(pa, mesh.positions[b as usize]);
    let l = (d[0] * d[0] + d[1] * d[1]).sqrt();
    mesh.positions[b as usize] = mesh
        .torus
        .wrap_point([pa[0] + d[0] / l * length, pa[1] + d[1] / l * length]);
}

#[test]
fn a_t1_reconnects_the_four_cells_and_keeps_the_tiling() {
    // The default new edge (1.5 l_T1), and one of a length given.
    a_t1_with(T1Rule::with_threshold(0.01), 0.015);
    a_t1_with(T1Rule::with_new_length(0.01, Some(0.037)), 0.037);
}

fn a_t1_with(rule: T1Rule, new_length: f64) {
    let sim = simulation(64, 3.8, 0.0, 21, 5.0);
    let mut mesh = sim.mesh().clone();
    // The shortest edge whose two cells have more than three sides.
    let (a, b, c1) = edges(&mesh)
        .into_iter()
        .filter(|&(a, b, _)| {
            cells_of_edge(&mesh, a, b)
                .iter()
                .all(|&c| mesh.cells[c].len() > 3)
        })
        .min_by(|x, y| {
            let len = |&(a, b, _): &(u32, u32, usize)| {
                let d = mesh
                    .torus
                    .delta(mesh.positions[a as usize], mesh.positions[b as usize]);
                d[0].hypot(d[1])
            };
            len(x).total_cmp(&len(y))
        })
        .unwrap();
    let c2 = *cells_of_edge(&mesh, a, b)
        .iter()
        .find(|&&c| c != c1)
        .unwrap();
    let third = |v: u32| -> usize {
        mesh.vertex_cells[v as usize]
            .iter()
            .map(|&c| c as usize)
            .find(|&c| c != c1 && c != c2)
            .unwrap()
    };
    let (c3, c4) = (third(a), third(b));
    let sides_before = [c1, c2, c3, c4].map(|c| mesh.cells[c].len());
    shorten_edge(&mut mesh, a, b, 0.004);
    mesh.check_invariants(0.0, 0)
        .expect("the shortened mesh is still a tiling");

    let outcome = apply_t1s(&mut mesh, &rule, &mut T1Scratch::default(), 0.0, 0).unwrap();
    assert_eq!(outcome.performed, 1);
    let sides_after = [c1, c2, c3, c4].map(|c| mesh.cells[c].len());
    assert_eq!(
        sides_after,
        [
            sides_before[0] - 1,
            sides_before[1] - 1,
            sides_before[2] + 1,
            sides_before[3] + 1
        ]
    );
    // The new edge joins c3 and c4, and has the rule's length.
    let mut shared = cells_of_edge(&mesh, a, b);
    shared.sort();
    let mut expected = vec![c3, c4];
    expected.sort();
    assert_eq!(shared, expected);
    let d = mesh
        .torus
        .delta(mesh.positions[a as usize], mesh.positions[b as usize]);
    assert!((d[0].hypot(d[1]) - new_length).abs() < 1e-12);
    // The new edge is perpendicular to the old one: a moved towards c1.
    assert!(mesh.cells[c1].contains(&a) && !mesh.cells[c1].contains(&b));
    assert!(mesh.cells[c2].contains(&b) && !mesh.cells[c2].contains(&a));
    mesh.check_invariants(0.0, 0)
        .expect("the tiling survives the T1");
}

#[test]
fn a_t1_that_would_leave_a_cell_with_two_sides_is_refused() {
    let sim = simulation(64, 3.8, 0.0, 22, 5.0);
    let mut mesh = sim.mesh().clone();
    let rule = T1Rule::with_threshold(0.01);
    let c = 0;
    // Forced T1s on the edges of cell 0 take one side from it each time: an
    // edge whose other cell can lose a side, and whose shortening leaves the
    // edges beside it long (moving its end moves theirs too).
    while mesh.cells[c].len() > 3 {
        let vs = mesh.cells[c].clone();
        let before = vs.len();
        let shortened = (0..vs.len())
            .map(|k| (vs[k], vs[(k + 1) % vs.len()]))
            .filter(|&(a, b)| {
                cells_of_edge(&mesh, a, b)
                    .iter()
                    .all(|&x| mesh.cells[x].len() > 3)
            })
            .find_map(|(a, b)| {
                let mut m = mesh.clone();
                shorten_edge(&mut m, a, b, 0.004);
                let outcome = apply_t1s(&mut m, &rule, &mut T1Scratch::default(), 0.0, 0).unwrap();
                (outcome.performed == 1).then_some(m)
            })
            .expect("an edge whose other cell can lose a side");
        mesh = shortened;
        assert_eq!(mesh.cells[c].len(), before - 1);
        mesh.check_invariants(0.0, 0).unwrap();
    }
    // ...until it is a triangle, which may not lose another.
    let (a, b) = (mesh.cells[c][0], mesh.cells[c][1]);
    shorten_edge(&mut mesh, a, b, 0.004);
    let outcome = apply_t1s(&mut mesh, &rule, &mut T1Scratch::default(), 0.0, 0).unwrap();
    assert_eq!(outcome.performed, 0);
    assert_eq!(outcome.refused, 1);
    assert_eq!(
        mesh.cells[c].len(),
        3,
        "the triangle must keep its three sides"
    );
    mesh.check_invariants(0.0, 0).unwrap();
}

/// The passes after the first look only where the last one changed the
/// mesh (and around it); they must leave nothing a scan of the whole mesh
/// would flip. With a long threshold most edges of a fresh tessellation
/// are short, and cells turn into triangles and back within one call (a
/// refused edge whose other cell then gains a side is the case to catch:
/// N = 36, seed 3, threshold 0.5 has one).
#[test]
fn t1_passes_leave_no_edge_a_whole_scan_would_flip() {
    let mut flipped = 0;
    for seed in 0..16 {
        for n in [16, 36, 64] {
            let mut streams = JobStreams::from_seed(seed);
            let Ok(mesh) = initial_mesh(n, 3.9, &mut streams) else {
                continue;
            };
            for threshold in [0.3, 0.5] {
                let rule = T1Rule::with_threshold(threshold);
                let mut scratch = T1Scratch::default();
                let mut m = mesh.clone();
                let Ok(first) = apply_t1s(&mut m, &rule, &mut scratch, 0.0, 0) else {
                    continue;
                };
                flipped += first.performed;
                let again = apply_t1s(&mut m, &rule, &mut scratch, 0.0, 0).unwrap();
                assert_eq!(
                    again.performed, 0,
                    "N = {n}, seed {seed}, threshold {threshold}"
                );
            }
        }
    }
    assert!(
        flipped > 1000,
        "the meshes should have had many T1s, had {flipped}"
    );
}
