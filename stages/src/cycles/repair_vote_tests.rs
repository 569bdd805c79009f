use super::*;

/// Shapes that are the same 10 vertices on a line (spacing 1), so the true map of every edge is
/// the identity.
fn line() -> Vec<[f64; 3]> {
    (0..10).map(|i| [i as f64, 0.0, 0.0]).collect()
}

fn identity() -> Vec<u32> {
    (0..10).collect()
}

fn complete(n: usize) -> Vec<(usize, usize)> {
    (0..n)
        .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
        .collect()
}

struct Collection {
    edges: Vec<(usize, usize)>,
    pairwise: Vec<Vec<u32>>,
    consistent: Vec<Vec<u32>>,
    vertices: Vec<Vec<[f64; 3]>>,
    areas: Vec<f64>,
}

impl Collection {
    fn new(shapes: usize) -> Self {
        let edges = complete(shapes);
        Collection {
            pairwise: vec![identity(); edges.len()],
            consistent: vec![identity(); edges.len()],
            edges,
            vertices: vec![line(); shapes],
            areas: vec![100.0; shapes],
        }
    }
    fn edge(&self, i: usize, j: usize) -> usize {
        self.edges.iter().position(|&e| e == (i, j)).unwrap()
    }
    fn vote(&self, fallback: f64) -> Result<(Vec<Vec<u32>>, RepairReport), CyclesError> {
        let p: Vec<&[u32]> = self.pairwise.iter().map(|m| m.as_slice()).collect();
        let c: Vec<&[u32]> = self.consistent.iter().map(|m| m.as_slice()).collect();
        let v: Vec<&[[f64; 3]]> = self.vertices.iter().map(|m| m.as_slice()).collect();
        vote_pointmaps(
            &VoteInput {
                edges: &self.edges,
                pairwise: &p,
                consistent: &c,
                vertices: &v,
                areas: &self.areas,
            },
            fallback,
        )
    }
}

/// A wrong pairwise image is repaired, and a wrong consistent image on a good edge is not
/// taken: the edge's own map is kept where the other shapes agree with it. The threshold rule
/// with τ = 0 would have taken both consistent images.
#[test]
fn repairs_bad_pairwise_images_and_keeps_good_ones() {
    let mut c = Collection::new(4);
    let (bad, good) = (c.edge(0, 1), c.edge(0, 2));
    c.pairwise[bad][3] = 9; // the edge is wrong at vertex 3 …
    c.consistent[good][5] = 8; // … and the collection is wrong on another edge at vertex 5
    let (maps, report) = c.vote(0.0).unwrap();
    for (e, m) in maps.iter().enumerate() {
        assert_eq!(m, &identity(), "edge {:?}", c.edges[e]);
    }
    assert_eq!(report.repaired_fraction[bad], 0.1);
    assert_eq!(report.repaired_fraction[good], 0.0);
}

/// The median: with three witnesses, one composite that lands on the wrong image does not
/// outvote the two that agree.
#[test]
fn a_minority_of_wrong_witnesses_does_not_decide() {
    let mut c = Collection::new(5); // witnesses of 0 → 1: shapes 2, 3, 4
    let e = c.edge(0, 1);
    c.pairwise[e][3] = 9;
    // Witness 2's path 0 → 2 → 1 agrees with the wrong image.
    let w = c.edge(0, 2);
    c.pairwise[w][3] = 7;
    let w2 = c.edge(2, 1);
    c.pairwise[w2][7] = 9;
    let (maps, _) = c.vote(0.0).unwrap();
    assert_eq!(maps[e][3], 3);
}

/// An edge whose ends share no neighbour has no witnesses: it gets the threshold rule.
#[test]
fn edges_without_witnesses_fall_back_to_the_threshold_rule() {
    let mut c = Collection::new(2);
    c.pairwise[0] = vec![0, 1, 2, 9, 9, 5, 6, 7, 8, 9];
    c.consistent[0] = vec![0, 2, 2, 3, 4, 5, 6, 7, 8, 9];
    let (maps, report) = c.vote(0.15).unwrap();
    let expected = repair_pointmaps(
        &[EdgeMaps {
            pairwise: &c.pairwise[0],
            consistent: &c.consistent[0],
            target_vertices: &c.vertices[1],
            target_area: 100.0,
        }],
        0.15,
    )
    .unwrap();
    assert_eq!(maps[0], expected.0[0]);
    assert_eq!(report.repaired_fraction[0], expected.1.repaired_fraction[0]);
    assert_eq!(maps[1], identity());
}

/// The listed order of the edges changes nothing but the order of the answers.
#[test]
fn edge_order_does_not_matter() {
    let mut c = Collection::new(4);
    for (e, m) in c.pairwise.iter_mut().enumerate() {
        m[(e * 3) % 10] = ((e * 7) % 10) as u32;
    }
    for (e, m) in c.consistent.iter_mut().enumerate() {
        m[(e * 5) % 10] = ((e * 3 + 1) % 10) as u32;
    }
    let (maps, _) = c.vote(0.03).unwrap();
    let order: Vec<usize> = (0..c.edges.len()).rev().collect();
    let reversed = Collection {
        edges: order.iter().map(|&e| c.edges[e]).collect(),
        pairwise: order.iter().map(|&e| c.pairwise[e].clone()).collect(),
        consistent: order.iter().map(|&e| c.consistent[e].clone()).collect(),
        vertices: c.vertices.clone(),
        areas: c.areas.clone(),
    };
    let (rmaps, _) = reversed.vote(0.03).unwrap();
    for (r, &e) in order.iter().enumerate() {
        assert_eq!(rmaps[r], maps[e]);
    }
}

#[test]
fn bad_input_is_refused() {
    let mut c = Collection::new(3);
    c.pairwise[0][2] = 10;
    assert!(matches!(c.vote(0.0), Err(CyclesError::Parameter { .. })));
    let mut c = Collection::new(3);
    c.consistent[1].pop();
    assert!(matches!(c.vote(0.0), Err(CyclesError::Length { .. })));
    let mut c = Collection::new(3);
    c.areas.pop();
    assert!(matches!(c.vote(0.0), Err(CyclesError::Length { .. })));
}

/// A consistent image that agrees better only by less than τ √area is not taken: a difference
/// of discretisation size is left to the edge's own map.
#[test]
fn small_disagreements_keep_the_edges_own_image() {
    let mut c = Collection::new(4);
    let e = c.edge(0, 1);
    c.pairwise[e][3] = 4; // one vertex off: scores 1 (p) and 0 (q)
    let (maps, _) = c.vote(0.15).unwrap(); // margin 0.15 × √100 = 1.5
    assert_eq!(maps[e][3], 4);
    let (maps, _) = c.vote(0.05).unwrap(); // margin 0.5
    assert_eq!(maps[e][3], 3);
    assert!(c.vote(f64::NAN).is_err());
}
