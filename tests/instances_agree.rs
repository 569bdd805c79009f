//! `status`, `graph` and `run` agree on a pipeline's stage instances: on a collection with
//! per-shape overrides and a k-nearest graph (both initial maps, two refiners, the collection
//! stages), the labels `status` lists are the nodes `graph` draws, and per stage the run used
//! (computed or found cached) exactly as many entries as `status` lists. The scheduler and
//! `graph` derive their instances from `crate::instances`; `status` is checked against it here.

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// `cycomatch ARGS` in `dir`: its standard output.
fn cycomatch(dir: &Path, args: &[&str]) -> Vec<u8> {
    common::cycomatch(dir, args).stdout
}

/// Per stage, the labels of `status --json --all`.
fn status(dir: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let v: serde_json::Value =
        serde_json::from_slice(&cycomatch(dir, &["status", "p.toml", "--json", "--all"])).unwrap();
    let mut out: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for t in v.as_array().unwrap() {
        out.entry(t["stage"].as_str().unwrap().to_string())
            .or_default()
            .insert(t["label"].as_str().unwrap().to_string());
    }
    out
}

/// The node names of `graph`, and the nodes named in arrows.
fn graph(dir: &Path) -> (BTreeSet<String>, BTreeSet<String>) {
    let dot = String::from_utf8(cycomatch(dir, &["graph", "p.toml"])).unwrap();
    let (mut nodes, mut in_arrows) = (BTreeSet::new(), BTreeSet::new());
    for line in dot.lines().map(str::trim).filter(|l| l.ends_with(';')) {
        if line.contains("\" -> \"") {
            for part in line.trim_end_matches(';').split(" -> ") {
                in_arrows.insert(part.trim_matches('"').to_string());
            }
        } else if let Some(rest) = line.strip_prefix('"') {
            nodes.insert(rest[..rest.find('"').unwrap()].to_string());
        }
    }
    (nodes, in_arrows)
}

#[test]
fn status_graph_and_run_list_the_same_instances() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    // Overrides of every per-shape stage, the eigenbasis included: the k-nearest graph ranks
    // each shape by its own eigenbasis, so the run makes no entry status does not list.
    std::fs::write(
        d.join("p.toml"),
        "[collection]\nsynthetic = { shapes = 5, subdivisions = 3 }\n\
         [graph]\nkind = \"knn\"\nk = 2\n\
         [pairwise]\ninit = \"fit_and_shot\"\nrefiners = [\"algorithm1\", \"zoomout\"]\n\
         [consistent_zoomout]\nenabled = true\nk_final = 30\n\
         [eigenbasis]\nk = 40\n[refine]\nk = 40\n[zoomout]\nk_end = 30\n\
         [descriptor_fit]\ndescriptor_k = 40\n\
         [shapes.synth_01.eigenbasis]\ntolerance = 1e-9\n\
         [shapes.synth_02.shot]\nradius_factor = 0.12\n\
         [shapes.synth_03.geodesics]\nmethod = \"edge_dijkstra\"\n",
    )
    .unwrap();
    let run: serde_json::Value =
        serde_json::from_slice(&cycomatch(d, &["run", "p.toml", "--json", "--quiet"])).unwrap();
    let st = status(d);
    let (nodes, in_arrows) = graph(d);

    let listed: BTreeSet<String> = st.values().flatten().cloned().collect();
    assert_eq!(listed, nodes, "status lists the instances graph draws");
    assert!(
        in_arrows.is_subset(&nodes),
        "every arrow joins drawn nodes: {:?}",
        in_arrows.difference(&nodes).collect::<Vec<_>>()
    );
    let used: BTreeMap<String, usize> = run["stages"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(s, c)| {
            let n = c["computed"].as_u64().unwrap() + c["cached"].as_u64().unwrap();
            (s.clone(), n as usize)
        })
        .collect();
    let listed_per_stage: BTreeMap<String, usize> =
        st.iter().map(|(s, l)| (s.clone(), l.len())).collect();
    assert_eq!(used, listed_per_stage, "the run used what status lists");
    for stage in [
        "eigenbasis",
        "geodesics",
        "shot",
        "initial_map",
        "algorithm1",
        "start_selection",
        "zoomout",
        "cycle_basis",
        "cycle_weights",
        "consistency",
        "consistent_pointmaps",
        "consistent_zoomout",
        "evaluation",
    ] {
        assert!(listed_per_stage.contains_key(stage), "{stage} is exercised");
    }
    // The per-shape overrides show on their nodes.
    let dot = String::from_utf8(cycomatch(d, &["graph", "p.toml"])).unwrap();
    assert!(
        dot.contains("shot/synth_02\\nradius_factor = 0.12"),
        "{dot}"
    );
    // After the run every instance is fresh.
    let v: serde_json::Value =
        serde_json::from_slice(&cycomatch(d, &["status", "p.toml", "--json"])).unwrap();
    assert!(
        v.as_array()
            .unwrap()
            .iter()
            .all(|t| t["state"].as_str() == Some("fresh")),
        "{v}"
    );
}
