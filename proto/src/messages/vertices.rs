//! The vertices of one convex body: a polygon's in the plane, or a polyhedron's in space.
//!
//! JSON: a list of `[x, y]` or of `[x, y, z]`, all of one length (the list's length says
//! which). Postcard: a tagged enum, `Plane` (variant 0) or `Space` (variant 1), then the
//! list, since a binary reader cannot look ahead at the list's first vertex. Since
//! version 9.

use std::fmt;

use serde::de::{Error as _, SeqAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// What a vertex list that is neither kind is refused as, in JSON.
const EXPECTING: &str = "a list of [x, y] or [x, y, z] vertices";

/// A convex body's vertices, in whatever frame the field holding them says.
#[derive(Debug, Clone, PartialEq)]
pub enum Vertices {
    /// `[x, y]` each: a polygon.
    Plane(Vec<[f64; 2]>),
    /// `[x, y, z]` each: a polyhedron.
    Space(Vec<[f64; 3]>),
}

impl Vertices {
    /// How many vertices.
    pub fn len(&self) -> usize {
        match self {
            Vertices::Plane(v) => v.len(),
            Vertices::Space(v) => v.len(),
        }
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// 2 for [`Vertices::Plane`], 3 for [`Vertices::Space`] (an empty list reads as the
    /// plane's).
    pub fn dimension(&self) -> u8 {
        match self {
            Vertices::Plane(_) => 2,
            Vertices::Space(_) => 3,
        }
    }

    /// The polygon's vertices, if these are in the plane.
    pub fn plane(&self) -> Option<&[[f64; 2]]> {
        match self {
            Vertices::Plane(v) => Some(v),
            Vertices::Space(_) => None,
        }
    }

    /// The polyhedron's vertices, if these are in space.
    pub fn space(&self) -> Option<&[[f64; 3]]> {
        match self {
            Vertices::Plane(_) => None,
            Vertices::Space(v) => Some(v),
        }
    }

    /// What a vertex of this kind is written as, for messages: `[x, y]` or `[x, y, z]`.
    pub fn vertex_form(dimension: u8) -> &'static str {
        if dimension == 3 {
            "[x, y, z]"
        } else {
            "[x, y]"
        }
    }
}

impl Default for Vertices {
    fn default() -> Self {
        Vertices::Plane(Vec::new())
    }
}

impl From<Vec<[f64; 2]>> for Vertices {
    fn from(v: Vec<[f64; 2]>) -> Self {
        Vertices::Plane(v)
    }
}

impl From<Vec<[f64; 3]>> for Vertices {
    fn from(v: Vec<[f64; 3]>) -> Self {
        Vertices::Space(v)
    }
}

impl FromIterator<[f64; 2]> for Vertices {
    fn from_iter<I: IntoIterator<Item = [f64; 2]>>(iter: I) -> Self {
        Vertices::Plane(iter.into_iter().collect())
    }
}

impl FromIterator<[f64; 3]> for Vertices {
    fn from_iter<I: IntoIterator<Item = [f64; 3]>>(iter: I) -> Self {
        Vertices::Space(iter.into_iter().collect())
    }
}

impl Serialize for Vertices {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match (self, s.is_human_readable()) {
            (Vertices::Plane(v), true) => v.serialize(s),
            (Vertices::Space(v), true) => v.serialize(s),
            (Vertices::Plane(v), false) => s.serialize_newtype_variant("Vertices", 0, "Plane", v),
            (Vertices::Space(v), false) => s.serialize_newtype_variant("Vertices", 1, "Space", v),
        }
    }
}

/// The binary form: the variant, then its list.
#[derive(Deserialize)]
#[serde(rename = "Vertices")]
enum Tagged {
    Plane(Vec<[f64; 2]>),
    Space(Vec<[f64; 3]>),
}

impl<'de> Deserialize<'de> for Vertices {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        if d.is_human_readable() {
            d.deserialize_seq(ListVisitor)
        } else {
            Ok(match Tagged::deserialize(d)? {
                Tagged::Plane(v) => Vertices::Plane(v),
                Tagged::Space(v) => Vertices::Space(v),
            })
        }
    }
}

/// One vertex of a JSON list: 2 or 3 numbers, `len` of them in `c`.
struct Point {
    c: [f64; 3],
    len: usize,
}

impl<'de> Deserialize<'de> for Point {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_seq(PointVisitor)
    }
}

struct PointVisitor;

impl<'de> Visitor<'de> for PointVisitor {
    type Value = Point;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("an [x, y] or [x, y, z] vertex")
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Point, A::Error> {
        let mut point = Point {
            c: [0.0; 3],
            len: 0,
        };
        while let Some(x) = seq.next_element::<f64>()? {
            if point.len == 3 {
                let mut len = 4;
                while seq.next_element::<serde::de::IgnoredAny>()?.is_some() {
                    len += 1;
                }
                return Err(A::Error::custom(format!(
                    "expected {EXPECTING}, got a vertex of {len} numbers"
                )));
            }
            point.c[point.len] = x;
            point.len += 1;
        }
        if point.len < 2 {
            return Err(A::Error::custom(format!(
                "expected {EXPECTING}, got a vertex of {} number(s)",
                point.len
            )));
        }
        Ok(point)
    }
}

struct ListVisitor;

impl<'de> Visitor<'de> for ListVisitor {
    type Value = Vertices;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(EXPECTING)
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Vertices, A::Error> {
        let Some(first) = seq.next_element::<Point>()? else {
            return Ok(Vertices::default());
        };
        let mixed = |k: usize, len: usize| {
            A::Error::custom(format!(
                "expected {EXPECTING}, all of one length: vertex 0 has {} numbers, vertex {k} \
                 has {len}",
                first.len
            ))
        };
        let mut k = 1;
        if first.len == 2 {
            let mut v = Vec::with_capacity(seq.size_hint().unwrap_or(0) + 1);
            v.push([first.c[0], first.c[1]]);
            while let Some(p) = seq.next_element::<Point>()? {
                if p.len != 2 {
                    return Err(mixed(k, p.len));
                }
                v.push([p.c[0], p.c[1]]);
                k += 1;
            }
            Ok(Vertices::Plane(v))
        } else {
            let mut v = Vec::with_capacity(seq.size_hint().unwrap_or(0) + 1);
            v.push(first.c);
            while let Some(p) = seq.next_element::<Point>()? {
                if p.len != 3 {
                    return Err(mixed(k, p.len));
                }
                v.push(p.c);
                k += 1;
            }
            Ok(Vertices::Space(v))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The plane's and space's lists in JSON as lists of 2 or 3 numbers each, in postcard
    /// as the variant index then the list (varint length, eight bytes a number).
    #[test]
    fn vertices_travel_as_documented() {
        let plane = Vertices::from(vec![[1.0, 2.0]]);
        let space = Vertices::from(vec![[1.0, 2.0, 3.0]]);
        assert_eq!(serde_json::to_string(&plane).unwrap(), "[[1.0,2.0]]");
        assert_eq!(serde_json::to_string(&space).unwrap(), "[[1.0,2.0,3.0]]");
        let num = |x: f64| x.to_le_bytes();
        let mut want = vec![0, 1];
        want.extend(num(1.0).into_iter().chain(num(2.0)));
        assert_eq!(postcard::to_stdvec(&plane).unwrap(), want);
        let mut want = vec![1, 1];
        want.extend(num(1.0).into_iter().chain(num(2.0)).chain(num(3.0)));
        assert_eq!(postcard::to_stdvec(&space).unwrap(), want);
        for v in [plane, space, Vertices::default()] {
            let json = serde_json::to_vec(&v).unwrap();
            assert_eq!(serde_json::from_slice::<Vertices>(&json).unwrap(), v);
            let post = postcard::to_stdvec(&v).unwrap();
            assert_eq!(postcard::from_bytes::<Vertices>(&post).unwrap(), v);
        }
        let read = |json: &str| serde_json::from_str::<Vertices>(json).unwrap();
        assert_eq!(read("[[0, 1], [2, 3.5]]").dimension(), 2);
        assert_eq!(
            read("[[0, 1, 2], [2, 3.5, -1]]").space().unwrap()[1][2],
            -1.0
        );
        assert_eq!(read("[]"), Vertices::Plane(Vec::new()));
    }

    /// A mixed list, a vertex of 1 or 4 numbers, a list that is not one: each refused,
    /// saying what a vertex list is.
    #[test]
    fn a_list_that_is_neither_kind_is_refused() {
        for bad in [
            "[[0, 1], [0, 1, 2]]",
            "[[0, 1, 2], [0, 1]]",
            "[[0, 1, 2, 3]]",
            "[[0]]",
            "[[]]",
            "\"square\"",
            "{\"x\": 1}",
        ] {
            let e = serde_json::from_str::<Vertices>(bad).unwrap_err();
            assert!(e.to_string().contains(EXPECTING), "{bad}: {e}");
        }
    }
}
