//! A small serde `Serializer` that turns any `T: Serialize` into canonical `Params`.
//!
//! It first builds a tree (`Node`) and then flattens it: maps and structs become dotted names;
//! a sequence of scalars (or of sequences of scalars) becomes one `List`; a sequence holding structs
//! is flattened with its indices (`weights.0.scale`). Enum variants: a unit variant is its name as a
//! string; a variant with data becomes a level named after the variant (`init.Shot.k`), so switching
//! variant shows up in `why` as parameters removed and added.
//!
//! Writing our own serializer (rather than going through `serde_json::Value`) keeps NaN and
//! infinities (JSON has neither) and rejects integers that do not fit in `i64` instead of rounding.

use serde::ser::{self, Serialize};

use crate::params::{ParamValue, Params, ParamsError};

enum Node {
    Leaf(ParamValue),
    Seq(Vec<Node>),
    Map(Vec<(String, Node)>),
}

impl ser::Error for ParamsError {
    fn custom<T: std::fmt::Display>(msg: T) -> Self {
        ParamsError::Custom(msg.to_string())
    }
}

pub(crate) fn flatten<T: Serialize + ?Sized>(value: &T) -> Result<Params, ParamsError> {
    let node = value.serialize(TreeSer)?;
    let mut out = Params::new();
    match node {
        Node::Leaf(ParamValue::Null) => {}
        Node::Map(_) => flatten_into(&mut out, "", node)?,
        // A bare scalar or list as the whole parameter set is named `value`.
        other => flatten_into(&mut out, "value", other)?,
    }
    Ok(out)
}

fn join(prefix: &str, name: &str) -> String {
    if prefix.is_empty() {
        name.to_string()
    } else {
        format!("{prefix}.{name}")
    }
}

fn has_map(node: &Node) -> bool {
    match node {
        Node::Leaf(_) => false,
        Node::Map(_) => true,
        Node::Seq(items) => items.iter().any(has_map),
    }
}

fn to_value(node: Node) -> ParamValue {
    match node {
        Node::Leaf(v) => v,
        Node::Seq(items) => ParamValue::List(items.into_iter().map(to_value).collect()),
        Node::Map(_) => unreachable!("to_value is only called on map-free trees"),
    }
}

fn flatten_into(out: &mut Params, prefix: &str, node: Node) -> Result<(), ParamsError> {
    match node {
        Node::Map(fields) => {
            for (name, child) in fields {
                flatten_into(out, &join(prefix, &name), child)?;
            }
            Ok(())
        }
        Node::Seq(items) if items.iter().any(has_map) => {
            for (i, child) in items.into_iter().enumerate() {
                flatten_into(out, &join(prefix, &i.to_string()), child)?;
            }
            Ok(())
        }
        leaf_or_list => {
            let v = to_value(leaf_or_list);
            if out.insert(prefix.to_string(), v).is_some() {
                return Err(ParamsError::Duplicate {
                    name: prefix.to_string(),
                });
            }
            Ok(())
        }
    }
}

struct TreeSer;

fn int<T: TryInto<i64> + ToString + Copy>(v: T) -> Result<Node, ParamsError> {
    v.try_into()
        .map(|i| Node::Leaf(ParamValue::Int(i)))
        .map_err(|_| ParamsError::IntOutOfRange {
            value: v.to_string(),
        })
}

struct SeqBuilder(Vec<Node>);
struct VariantSeqBuilder(&'static str, Vec<Node>);
struct MapBuilder {
    fields: Vec<(String, Node)>,
    pending_key: Option<String>,
}
struct VariantMapBuilder(&'static str, Vec<(String, Node)>);

impl ser::Serializer for TreeSer {
    type Ok = Node;
    type Error = ParamsError;
    type SerializeSeq = SeqBuilder;
    type SerializeTuple = SeqBuilder;
    type SerializeTupleStruct = SeqBuilder;
    type SerializeTupleVariant = VariantSeqBuilder;
    type SerializeMap = MapBuilder;
    type SerializeStruct = MapBuilder;
    type SerializeStructVariant = VariantMapBuilder;

    fn serialize_bool(self, v: bool) -> Result<Node, ParamsError> {
        Ok(Node::Leaf(ParamValue::Bool(v)))
    }
    fn serialize_i8(self, v: i8) -> Result<Node, ParamsError> {
        int(v)
    }
    fn serialize_i16(self, v: i16) -> Result<Node, ParamsError> {
        int(v)
    }
    fn serialize_i32(self, v: i32) -> Result<Node, ParamsError> {
        int(v)
    }
    fn serialize_i64(self, v: i64) -> Result<Node, ParamsError> {
        int(v)
    }
    fn serialize_i128(self, v: i128) -> Result<Node, ParamsError> {
        int(v)
    }
    fn serialize_u8(self, v: u8) -> Result<Node, ParamsError> {
        int(v)
    }
    fn serialize_u16(self, v: u16) -> Result<Node, ParamsError> {
        int(v)
    }
    fn serialize_u32(self, v: u32) -> Result<Node, ParamsError> {
        int(v)
    }
    fn serialize_u64(self, v: u64) -> Result<Node, ParamsError> {
        int(v)
    }
    fn serialize_u128(self, v: u128) -> Result<Node, ParamsError> {
        int(v)
    }
    fn serialize_f32(self, v: f32) -> Result<Node, ParamsError> {
        Ok(Node::Leaf(ParamValue::Float(v as f64)))
    }
    fn serialize_f64(self, v: f64) -> Result<Node, ParamsError> {
        Ok(Node::Leaf(ParamValue::Float(v)))
    }
    fn serialize_char(self, v: char) -> Result<Node, ParamsError> {
        Ok(Node::Leaf(ParamValue::Str(v.to_string())))
    }
    fn serialize_str(self, v: &str) -> Result<Node, ParamsError> {
        Ok(Node::Leaf(ParamValue::Str(v.to_string())))
    }
    fn serialize_bytes(self, v: &[u8]) -> Result<Node, ParamsError> {
        Ok(Node::Seq(
            v.iter()
                .map(|b| Node::Leaf(ParamValue::Int(*b as i64)))
                .collect(),
        ))
    }
    fn serialize_none(self) -> Result<Node, ParamsError> {
        Ok(Node::Leaf(ParamValue::Null))
    }
    fn serialize_some<T: Serialize + ?Sized>(self, value: &T) -> Result<Node, ParamsError> {
        value.serialize(self)
    }
    fn serialize_unit(self) -> Result<Node, ParamsError> {
        Ok(Node::Leaf(ParamValue::Null))
    }
    fn serialize_unit_struct(self, _: &'static str) -> Result<Node, ParamsError> {
        Ok(Node::Leaf(ParamValue::Null))
    }
    fn serialize_unit_variant(
        self,
        _: &'static str,
        _: u32,
        variant: &'static str,
    ) -> Result<Node, ParamsError> {
        Ok(Node::Leaf(ParamValue::Str(variant.to_string())))
    }
    fn serialize_newtype_struct<T: Serialize + ?Sized>(
        self,
        _: &'static str,
        value: &T,
    ) -> Result<Node, ParamsError> {
        value.serialize(self)
    }
    fn serialize_newtype_variant<T: Serialize + ?Sized>(
        self,
        _: &'static str,
        _: u32,
        variant: &'static str,
        value: &T,
    ) -> Result<Node, ParamsError> {
        Ok(Node::Map(vec![(
            variant.to_string(),
            value.serialize(self)?,
        )]))
    }
    fn serialize_seq(self, len: Option<usize>) -> Result<SeqBuilder, ParamsError> {
        Ok(SeqBuilder(Vec::with_capacity(len.unwrap_or(0))))
    }
    fn serialize_tuple(self, len: usize) -> Result<SeqBuilder, ParamsError> {
        Ok(SeqBuilder(Vec::with_capacity(len)))
    }
    fn serialize_tuple_struct(
        self,
        _: &'static str,
        len: usize,
    ) -> Result<SeqBuilder, ParamsError> {
        Ok(SeqBuilder(Vec::with_capacity(len)))
    }
    fn serialize_tuple_variant(
        self,
        _: &'static str,
        _: u32,
        variant: &'static str,
        len: usize,
    ) -> Result<VariantSeqBuilder, ParamsError> {
        Ok(VariantSeqBuilder(variant, Vec::with_capacity(len)))
    }
    fn serialize_map(self, _: Option<usize>) -> Result<MapBuilder, ParamsError> {
        Ok(MapBuilder {
            fields: Vec::new(),
            pending_key: None,
        })
    }
    fn serialize_struct(self, _: &'static str, _: usize) -> Result<MapBuilder, ParamsError> {
        self.serialize_map(None)
    }
    fn serialize_struct_variant(
        self,
        _: &'static str,
        _: u32,
        variant: &'static str,
        _: usize,
    ) -> Result<VariantMapBuilder, ParamsError> {
        Ok(VariantMapBuilder(variant, Vec::new()))
    }
}

impl ser::SerializeSeq for SeqBuilder {
    type Ok = Node;
    type Error = ParamsError;
    fn serialize_element<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<(), ParamsError> {
        self.0.push(v.serialize(TreeSer)?);
        Ok(())
    }
    fn end(self) -> Result<Node, ParamsError> {
        Ok(Node::Seq(self.0))
    }
}
impl ser::SerializeTuple for SeqBuilder {
    type Ok = Node;
    type Error = ParamsError;
    fn serialize_element<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<(), ParamsError> {
        ser::SerializeSeq::serialize_element(self, v)
    }
    fn end(self) -> Result<Node, ParamsError> {
        Ok(Node::Seq(self.0))
    }
}
impl ser::SerializeTupleStruct for SeqBuilder {
    type Ok = Node;
    type Error = ParamsError;
    fn serialize_field<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<(), ParamsError> {
        ser::SerializeSeq::serialize_element(self, v)
    }
    fn end(self) -> Result<Node, ParamsError> {
        Ok(Node::Seq(self.0))
    }
}
impl ser::SerializeTupleVariant for VariantSeqBuilder {
    type Ok = Node;
    type Error = ParamsError;
    fn serialize_field<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<(), ParamsError> {
        self.1.push(v.serialize(TreeSer)?);
        Ok(())
    }
    fn end(self) -> Result<Node, ParamsError> {
        Ok(Node::Map(vec![(self.0.to_string(), Node::Seq(self.1))]))
    }
}
impl ser::SerializeMap for MapBuilder {
    type Ok = Node;
    type Error = ParamsError;
    fn serialize_key<T: Serialize + ?Sized>(&mut self, key: &T) -> Result<(), ParamsError> {
        self.pending_key = Some(key.serialize(KeySer)?);
        Ok(())
    }
    fn serialize_value<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<(), ParamsError> {
        let key = self
            .pending_key
            .take()
            .ok_or_else(|| ParamsError::Custom("map value without a key".into()))?;
        self.fields.push((key, v.serialize(TreeSer)?));
        Ok(())
    }
    fn end(self) -> Result<Node, ParamsError> {
        Ok(Node::Map(self.fields))
    }
}
impl ser::SerializeStruct for MapBuilder {
    type Ok = Node;
    type Error = ParamsError;
    fn serialize_field<T: Serialize + ?Sized>(
        &mut self,
        key: &'static str,
        v: &T,
    ) -> Result<(), ParamsError> {
        self.fields.push((key.to_string(), v.serialize(TreeSer)?));
        Ok(())
    }
    fn end(self) -> Result<Node, ParamsError> {
        Ok(Node::Map(self.fields))
    }
}
impl ser::SerializeStructVariant for VariantMapBuilder {
    type Ok = Node;
    type Error = ParamsError;
    fn serialize_field<T: Serialize + ?Sized>(
        &mut self,
        key: &'static str,
        v: &T,
    ) -> Result<(), ParamsError> {
        self.1.push((key.to_string(), v.serialize(TreeSer)?));
        Ok(())
    }
    fn end(self) -> Result<Node, ParamsError> {
        Ok(Node::Map(vec![(self.0.to_string(), Node::Map(self.1))]))
    }
}

/// Map keys become names: strings as they are, integers and bools in decimal, unit variants by name.
struct KeySer;

fn bad_key(found: &'static str) -> ParamsError {
    ParamsError::BadMapKey { found }
}

macro_rules! key_to_string {
    ($($f:ident: $t:ty),*) => {
        $(fn $f(self, v: $t) -> Result<String, ParamsError> { Ok(v.to_string()) })*
    };
}

impl ser::Serializer for KeySer {
    type Ok = String;
    type Error = ParamsError;
    type SerializeSeq = ser::Impossible<String, ParamsError>;
    type SerializeTuple = ser::Impossible<String, ParamsError>;
    type SerializeTupleStruct = ser::Impossible<String, ParamsError>;
    type SerializeTupleVariant = ser::Impossible<String, ParamsError>;
    type SerializeMap = ser::Impossible<String, ParamsError>;
    type SerializeStruct = ser::Impossible<String, ParamsError>;
    type SerializeStructVariant = ser::Impossible<String, ParamsError>;

    key_to_string!(serialize_bool: bool, serialize_i8: i8, serialize_i16: i16, serialize_i32: i32,
        serialize_i64: i64, serialize_i128: i128, serialize_u8: u8, serialize_u16: u16,
        serialize_u32: u32, serialize_u64: u64, serialize_u128: u128, serialize_char: char,
        serialize_str: &str);

    fn serialize_f32(self, _: f32) -> Result<String, ParamsError> {
        Err(bad_key("a float"))
    }
    fn serialize_f64(self, _: f64) -> Result<String, ParamsError> {
        Err(bad_key("a float"))
    }
    fn serialize_bytes(self, _: &[u8]) -> Result<String, ParamsError> {
        Err(bad_key("bytes"))
    }
    fn serialize_none(self) -> Result<String, ParamsError> {
        Err(bad_key("None"))
    }
    fn serialize_some<T: Serialize + ?Sized>(self, v: &T) -> Result<String, ParamsError> {
        v.serialize(self)
    }
    fn serialize_unit(self) -> Result<String, ParamsError> {
        Err(bad_key("()"))
    }
    fn serialize_unit_struct(self, _: &'static str) -> Result<String, ParamsError> {
        Err(bad_key("a unit struct"))
    }
    fn serialize_unit_variant(
        self,
        _: &'static str,
        _: u32,
        variant: &'static str,
    ) -> Result<String, ParamsError> {
        Ok(variant.to_string())
    }
    fn serialize_newtype_struct<T: Serialize + ?Sized>(
        self,
        _: &'static str,
        v: &T,
    ) -> Result<String, ParamsError> {
        v.serialize(self)
    }
    fn serialize_newtype_variant<T: Serialize + ?Sized>(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: &T,
    ) -> Result<String, ParamsError> {
        Err(bad_key("an enum variant with data"))
    }
    fn serialize_seq(self, _: Option<usize>) -> Result<Self::SerializeSeq, ParamsError> {
        Err(bad_key("a sequence"))
    }
    fn serialize_tuple(self, _: usize) -> Result<Self::SerializeTuple, ParamsError> {
        Err(bad_key("a tuple"))
    }
    fn serialize_tuple_struct(
        self,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeTupleStruct, ParamsError> {
        Err(bad_key("a tuple struct"))
    }
    fn serialize_tuple_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeTupleVariant, ParamsError> {
        Err(bad_key("a tuple variant"))
    }
    fn serialize_map(self, _: Option<usize>) -> Result<Self::SerializeMap, ParamsError> {
        Err(bad_key("a map"))
    }
    fn serialize_struct(
        self,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeStruct, ParamsError> {
        Err(bad_key("a struct"))
    }
    fn serialize_struct_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeStructVariant, ParamsError> {
        Err(bad_key("a struct variant"))
    }
}

#[cfg(test)]
mod tests {
    use std::collections::HashMap;

    use serde::Serialize;

    use crate::params::{params_from, ParamValue as V, ParamsError};

    #[derive(Serialize)]
    struct Refine {
        alpha: f64,
        iters: u32,
    }
    #[derive(Serialize)]
    #[allow(dead_code)]
    enum Init {
        Shot { k: usize },
        Fit,
    }
    #[derive(Serialize)]
    struct Weight {
        scale: f32,
    }
    #[derive(Serialize)]
    struct P {
        refine: Refine,
        init: Init,
        mode: Init,
        sizes: Vec<u32>,
        grid: Vec<Vec<i8>>,
        weights: Vec<Weight>,
        name: String,
        cap: Option<u64>,
        tags: HashMap<String, bool>,
    }

    #[test]
    fn nested_structs_enums_lists_flatten_to_dotted_names() {
        let p = P {
            refine: Refine {
                alpha: 0.3,
                iters: 7,
            },
            init: Init::Shot { k: 5 },
            mode: Init::Fit,
            sizes: vec![1, 2],
            grid: vec![vec![1], vec![-2, 3]],
            weights: vec![Weight { scale: 0.5 }, Weight { scale: 2.0 }],
            name: "x".into(),
            cap: None,
            tags: [("b".to_string(), true), ("a".to_string(), false)].into(),
        };
        let got = params_from(&p).unwrap();
        let names: Vec<&str> = got.keys().map(|s| s.as_str()).collect();
        assert_eq!(
            names,
            [
                "cap",
                "grid",
                "init.Shot.k",
                "mode",
                "name",
                "refine.alpha",
                "refine.iters",
                "sizes",
                "tags.a",
                "tags.b",
                "weights.0.scale",
                "weights.1.scale"
            ]
        );
        assert_eq!(got["refine.alpha"], V::Float(0.3));
        assert_eq!(got["init.Shot.k"], V::Int(5));
        assert_eq!(got["mode"], V::Str("Fit".into()));
        assert_eq!(got["sizes"], V::List(vec![V::Int(1), V::Int(2)]));
        assert_eq!(
            got["grid"],
            V::List(vec![
                V::List(vec![V::Int(1)]),
                V::List(vec![V::Int(-2), V::Int(3)])
            ])
        );
        assert_eq!(got["weights.1.scale"], V::Float(2.0));
        assert_eq!(got["cap"], V::Null);
        assert_eq!(got["tags.b"], V::Bool(true));
    }

    #[test]
    fn hashmap_order_does_not_matter() {
        let mut a = HashMap::new();
        let mut b = HashMap::new();
        for i in 0..50 {
            a.insert(format!("k{i}"), i);
        }
        for i in (0..50).rev() {
            b.insert(format!("k{i}"), i);
        }
        assert_eq!(params_from(&a).unwrap(), params_from(&b).unwrap());
    }

    #[test]
    fn huge_integers_are_rejected_not_rounded() {
        #[derive(Serialize)]
        struct Big {
            n: u64,
        }
        assert!(matches!(
            params_from(&Big { n: u64::MAX }),
            Err(ParamsError::IntOutOfRange { .. })
        ));
        assert_eq!(
            params_from(&Big { n: 1 << 62 }).unwrap()["n"],
            V::Int(1 << 62)
        );
    }

    #[test]
    fn unit_params_are_empty_and_nan_is_kept() {
        assert!(params_from(&()).unwrap().is_empty());
        #[derive(Serialize)]
        struct F {
            x: f64,
        }
        assert!(matches!(params_from(&F { x: f64::NAN }).unwrap()["x"], V::Float(x) if x.is_nan()));
    }
}
