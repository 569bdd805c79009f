//! The inspection API the CLI prints: list, show (by unique prefix), du, all serialisable to JSON.

mod common;

use std::collections::BTreeMap;

use cycomatch_cache::{CacheError, DType, KeyDescription, ParamValue, Store};

#[test]
fn list_show_du_describe_the_store() {
    let dir = common::scratch();
    let store = Store::open(dir.path()).unwrap();
    let mut keys = Vec::new();
    for (stage, i) in [("eigenbasis", 0), ("eigenbasis", 1), ("edge_map", 0)] {
        let d = KeyDescription::new(stage, 3, [("i".to_string(), ParamValue::Int(i))].into());
        let a = store.put_array(&vec![i as u32; 100], &[10, 10]).unwrap();
        let b = store.put_value(&format!("note {i}")).unwrap();
        let outputs: BTreeMap<_, _> = [("a".to_string(), a), ("b".to_string(), b)].into();
        keys.push(
            store
                .put_action(&d, &format!("{stage}/s{i}"), outputs)
                .unwrap(),
        );
    }
    let list = store.list().unwrap();
    let stages: Vec<(&str, &str)> = list
        .iter()
        .map(|e| (e.stage.as_str(), e.label.as_str()))
        .collect();
    assert_eq!(
        stages,
        [
            ("edge_map", "edge_map/s0"),
            ("eigenbasis", "eigenbasis/s0"),
            ("eigenbasis", "eigenbasis/s1")
        ]
    );
    assert_eq!(list[0].total_size, keys[2].total_size());
    assert!(list[0].created > 0 && list[0].last_used >= list[0].created.saturating_sub(1));

    let m = &keys[1];
    let hex = m.key.to_hex();
    // The shortest prefix that is unique among the three.
    let prefix = (1..=64)
        .map(|n| &hex[..n])
        .find(|p| {
            keys.iter()
                .filter(|k| k.key.to_hex().starts_with(p))
                .count()
                == 1
        })
        .unwrap();
    let shown = store.show(prefix).unwrap();
    assert_eq!(shown.key, m.key);
    assert_eq!(shown.description, m.description);
    let a = shown.outputs.iter().find(|o| o.name == "a").unwrap();
    assert_eq!(
        (a.dtype, a.shape.clone(), a.size, a.present),
        (Some(DType::U32), Some(vec![10, 10]), 464, true)
    );
    let b = shown.outputs.iter().find(|o| o.name == "b").unwrap();
    assert_eq!((b.dtype, b.shape.clone()), (None, None));
    assert!(matches!(store.show(""), Err(CacheError::BadHex { .. })));
    assert!(matches!(store.show("xyz"), Err(CacheError::BadHex { .. })));
    let absent = (0..16u8)
        .map(|d| format!("{d:x}"))
        .find(|p| !keys.iter().any(|k| k.key.to_hex().starts_with(p.as_str())))
        .unwrap();
    assert!(matches!(
        store.show(&absent),
        Err(CacheError::NoSuchEntry { .. })
    ));

    let du = store.du().unwrap();
    assert_eq!(du.manifest_count, 3);
    // edge_map/s0 has the same bytes as eigenbasis/s0: stored once.
    assert_eq!(du.blob_count, 4);
    assert_eq!(
        du.by_stage["eigenbasis"],
        keys[0].total_size() + keys[1].total_size()
    );
    assert_eq!(du.by_stage["edge_map"], keys[2].total_size());
    // Counted once: edge_map's only blob is also eigenbasis/s0's, so it is stored under one of
    // them (the older entry; within one second, the smaller key) and the stages add up to the
    // blobs.
    assert_eq!(du.stored_by_stage.values().sum::<u64>(), du.blobs);
    assert_eq!(
        du.stored_by_stage["eigenbasis"] + du.stored_by_stage["edge_map"],
        du.by_stage["eigenbasis"]
    );
    assert!(du.stored_by_stage["edge_map"] <= keys[2].total_size());
    assert_eq!(du.blobs, keys[0].total_size() + keys[1].total_size());
    assert_eq!(
        du.total,
        du.blobs + du.manifests + du.metadata + du.quarantine + du.temp
    );

    let json = serde_json::to_string(&shown).unwrap();
    assert!(json.contains(&hex), "digests and keys print as hex: {json}");
    assert!(json.contains("\"u32\""));
    serde_json::to_string(&list).unwrap();
    serde_json::to_string(&du).unwrap();
    serde_json::to_string(&store.verify(false).unwrap()).unwrap();
    let why = store
        .why(
            "eigenbasis/s0",
            &KeyDescription::new(
                "eigenbasis",
                4,
                [("i".to_string(), ParamValue::Int(0))].into(),
            ),
        )
        .unwrap();
    let json = serde_json::to_string(&why).unwrap();
    assert_eq!(json, r#"[{"reason":"version_changed","old":3,"new":4}]"#);
}
