//! The lens as each of our JSON files spells it. There is one lens type, [`RationalLens`]; the files that
//! carry one name its parameters differently (`calibration.json` with units in its keys, `views.json` flat
//! beside the pose, the hand-eye report without the image size), and those bytes are a contract. Each
//! spelling is a [`LensKeys`], and a serde `with` module per file reads and writes the lens in it.

use serde::de::{Error as _, MapAccess, Visitor};
use serde::ser::SerializeMap;
use serde::{Deserializer, Serializer};

use crate::lens::RationalLens;

/// How the six radial coefficients are spelt.
#[derive(Clone, Copy, Debug)]
pub enum RadialKeys {
    /// One key holding `[k1, …, k6]`.
    Array(&'static str),
    /// One key each, `k1` to `k6`.
    Split([&'static str; 6]),
}

/// The key of each lens parameter in one file, in the order they are written; `None`: the file leaves it out
/// (read back as 0 for a size, ∞ for the valid radius).
#[derive(Clone, Copy, Debug)]
pub struct LensKeys {
    /// Image width and height, pixels.
    pub size: Option<[&'static str; 2]>,
    /// `fx`, `fy`, `cx`, `cy`, pixels.
    pub pinhole: [&'static str; 4],
    /// `k1` … `k6`.
    pub radial: RadialKeys,
    /// `p1`, `p2`.
    pub tangential: [&'static str; 2],
    /// The valid normalised radius.
    pub max_radius: Option<&'static str>,
}

/// `calibration.json` of a capture folder (`depth_camera`, `color_camera`): every key carries its unit.
pub const CALIBRATION_JSON: LensKeys = LensKeys {
    size: Some(["width_px", "height_px"]),
    pinhole: ["fx_px", "fy_px", "cx_px", "cy_px"],
    radial: RadialKeys::Split(["k1", "k2", "k3", "k4", "k5", "k6"]),
    tangential: ["p1", "p2"],
    max_radius: Some("max_radius_normalised"),
};

/// `views.json` of a scene folder: the depth lens's parameters flat in each view.
pub const VIEWS_JSON: LensKeys = LensKeys {
    size: Some(["width", "height"]),
    pinhole: ["fx", "fy", "cx", "cy"],
    radial: RadialKeys::Split(["k1", "k2", "k3", "k4", "k5", "k6"]),
    tangential: ["p1", "p2"],
    max_radius: Some("max_radius"),
};

/// The hand-eye report's estimated and true intrinsics: the parameters a calibration solves for, no size.
pub const INTRINSICS: LensKeys = LensKeys {
    size: None,
    pinhole: ["fx", "fy", "cx", "cy"],
    radial: RadialKeys::Array("k"),
    tangential: ["p1", "p2"],
    max_radius: None,
};

impl LensKeys {
    /// Writes `lens` as a map in this spelling (also inside a `#[serde(flatten)]` field).
    pub fn serialize<S: Serializer>(&self, lens: &RationalLens, serializer: S) -> Result<S::Ok, S::Error> {
        let mut map = serializer.serialize_map(None)?;
        if let Some([w, h]) = self.size {
            map.serialize_entry(w, &lens.width)?;
            map.serialize_entry(h, &lens.height)?;
        }
        for (key, value) in self.pinhole.iter().zip([lens.fx, lens.fy, lens.cx, lens.cy]) {
            map.serialize_entry(key, &value)?;
        }
        match self.radial {
            RadialKeys::Array(key) => map.serialize_entry(key, &lens.k)?,
            RadialKeys::Split(keys) => {
                for (key, value) in keys.iter().zip(lens.k) {
                    map.serialize_entry(key, &value)?;
                }
            }
        }
        map.serialize_entry(self.tangential[0], &lens.p1)?;
        map.serialize_entry(self.tangential[1], &lens.p2)?;
        if let Some(key) = self.max_radius {
            map.serialize_entry(key, &lens.max_radius)?;
        }
        map.end()
    }

    /// Reads a lens in this spelling: every key it names is required, any other key is an error.
    pub fn deserialize<'de, D: Deserializer<'de>>(&'static self, deserializer: D) -> Result<RationalLens, D::Error> {
        deserializer.deserialize_map(LensVisitor(self))
    }

    /// Every key, in the order written.
    #[must_use]
    pub fn keys(&self) -> Vec<&'static str> {
        let mut keys: Vec<&'static str> = self.size.map(Vec::from).unwrap_or_default();
        keys.extend(self.pinhole);
        match self.radial {
            RadialKeys::Array(key) => keys.push(key),
            RadialKeys::Split(split) => keys.extend(split),
        }
        keys.extend(self.tangential);
        keys.extend(self.max_radius);
        keys
    }

    /// Assembles a lens from a reader of its values, asked in the order written: `size` for a width or height
    /// key, `array6` for an [`RadialKeys::Array`] key, `number` for every other. For readers with their own
    /// errors (the capture-folder reader names the file and field); the serde modules use it too.
    pub fn read<E>(
        &self,
        mut number: impl FnMut(&'static str) -> Result<f64, E>,
        mut size: impl FnMut(&'static str) -> Result<u32, E>,
        mut array6: impl FnMut(&'static str) -> Result<[f64; 6], E>,
    ) -> Result<RationalLens, E> {
        let (width, height) = match self.size {
            Some([w, h]) => (size(w)?, size(h)?),
            None => (0, 0),
        };
        let [fx, fy, cx, cy] = self.pinhole;
        let (fx, fy, cx, cy) = (number(fx)?, number(fy)?, number(cx)?, number(cy)?);
        let k = match self.radial {
            RadialKeys::Array(key) => array6(key)?,
            RadialKeys::Split(split) => {
                let mut k = [0.0; 6];
                for (value, key) in k.iter_mut().zip(split) {
                    *value = number(key)?;
                }
                k
            }
        };
        let (p1, p2) = (number(self.tangential[0])?, number(self.tangential[1])?);
        let max_radius = match self.max_radius {
            Some(key) => number(key)?,
            None => f64::INFINITY,
        };
        Ok(RationalLens { width, height, fx, fy, cx, cy, k, p1, p2, max_radius })
    }
}

struct LensVisitor(&'static LensKeys);

impl<'de> Visitor<'de> for LensVisitor {
    type Value = RationalLens;

    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "a lens object with the keys {}", self.0.keys().join(", "))
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<RationalLens, A::Error> {
        let keys = self.0;
        let all = keys.keys();
        let (mut sizes, mut numbers, mut arrays) = (Vec::new(), Vec::new(), Vec::new());
        let mut seen: Vec<&'static str> = Vec::new();
        while let Some(key) = map.next_key::<String>()? {
            let Some(&known) = all.iter().find(|k| **k == key) else {
                return Err(A::Error::custom(format!("unknown field `{key}` (a lens has {})", all.join(", "))));
            };
            if seen.contains(&known) {
                return Err(A::Error::duplicate_field(known));
            }
            seen.push(known);
            if keys.size.is_some_and(|s| s.contains(&known)) {
                sizes.push((known, map.next_value::<u32>()?));
            } else if matches!(keys.radial, RadialKeys::Array(k) if k == known) {
                arrays.push((known, map.next_value::<[f64; 6]>()?));
            } else {
                numbers.push((known, map.next_value::<f64>()?));
            }
        }
        fn take<T: Copy, E: serde::de::Error>(values: &[(&'static str, T)], key: &'static str) -> Result<T, E> {
            values.iter().find(|(k, _)| *k == key).map(|(_, v)| *v).ok_or_else(|| E::missing_field(key))
        }
        keys.read(|k| take(&numbers, k), |k| take(&sizes, k), |k| take(&arrays, k))
    }
}

/// The serde `with` modules, one per file: `#[serde(with = "interchange::lens_keys::calibration_json")]`.
macro_rules! with_module {
    ($name:ident, $keys:ident) => {
        #[doc = concat!("A [`RationalLens`] field spelt as [`", stringify!($keys), "`].")]
        pub mod $name {
            use serde::{Deserializer, Serializer};

            use super::$keys;
            use crate::lens::RationalLens;

            /// Writes the lens.
            pub fn serialize<S: Serializer>(lens: &RationalLens, serializer: S) -> Result<S::Ok, S::Error> {
                $keys.serialize(lens, serializer)
            }

            /// Reads the lens.
            pub fn deserialize<'de, D: Deserializer<'de>>(deserializer: D) -> Result<RationalLens, D::Error> {
                $keys.deserialize(deserializer)
            }
        }
    };
}

with_module!(calibration_json, CALIBRATION_JSON);
with_module!(views_json, VIEWS_JSON);
with_module!(intrinsics, INTRINSICS);

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(serde::Serialize, serde::Deserialize, PartialEq, Debug)]
    struct Calibration {
        #[serde(with = "calibration_json")]
        lens: RationalLens,
    }

    #[derive(serde::Serialize)]
    struct View {
        name: &'static str,
        #[serde(flatten, with = "views_json")]
        lens: RationalLens,
        after: u8,
    }

    fn lens() -> RationalLens {
        RationalLens {
            width: 640,
            height: 576,
            fx: 504.5,
            fy: 505.0,
            cx: 321.7,
            cy: 337.6,
            k: [3.13, 2.32, 0.13, 3.46, 3.35, 0.66],
            p1: 1e-4,
            p2: -2e-4,
            max_radius: 1.74,
        }
    }

    #[test]
    fn each_spelling_writes_its_keys_in_order_and_reads_back() {
        let text = serde_json::to_string(&Calibration { lens: lens() }).expect("writes");
        assert_eq!(
            text,
            r#"{"lens":{"width_px":640,"height_px":576,"fx_px":504.5,"fy_px":505.0,"cx_px":321.7,"cy_px":337.6,"k1":3.13,"k2":2.32,"k3":0.13,"k4":3.46,"k5":3.35,"k6":0.66,"p1":0.0001,"p2":-0.0002,"max_radius_normalised":1.74}}"#
        );
        assert_eq!(serde_json::from_str::<Calibration>(&text).expect("reads").lens, lens());
        let view = serde_json::to_string(&View { name: "frontal", lens: lens(), after: 1 }).expect("writes");
        assert!(view.starts_with(r#"{"name":"frontal","width":640,"height":576,"fx":504.5,"#), "{view}");
        assert!(view.ends_with(r#""p2":-0.0002,"max_radius":1.74,"after":1}"#), "{view}");
        let mut out = Vec::new();
        INTRINSICS.serialize(&lens(), &mut serde_json::Serializer::new(&mut out)).expect("writes");
        let text = String::from_utf8(out).expect("utf-8");
        assert_eq!(
            text,
            r#"{"fx":504.5,"fy":505.0,"cx":321.7,"cy":337.6,"k":[3.13,2.32,0.13,3.46,3.35,0.66],"p1":0.0001,"p2":-0.0002}"#
        );
        let back = INTRINSICS.deserialize(&mut serde_json::Deserializer::from_str(&text)).expect("reads");
        assert_eq!((back.fx, back.k, back.p2, back.width, back.max_radius), (504.5, lens().k, -2e-4, 0, f64::INFINITY));
    }

    #[test]
    fn unknown_missing_and_repeated_keys_are_errors() {
        let good = serde_json::to_value(Calibration { lens: lens() }).expect("writes");
        let mut unknown = good.clone();
        unknown["lens"]["k7"] = 1.0.into();
        let e = serde_json::from_value::<Calibration>(unknown).expect_err("unknown key").to_string();
        assert!(e.contains("k7"), "{e}");
        let mut missing = good.clone();
        missing["lens"].as_object_mut().expect("object").remove("cy_px");
        let e = serde_json::from_value::<Calibration>(missing).expect_err("missing key").to_string();
        assert!(e.contains("cy_px"), "{e}");
        let repeated = r#"{"lens":{"width_px":1,"width_px":2}}"#;
        assert!(serde_json::from_str::<Calibration>(repeated).is_err());
        let mut wrong_type = good;
        wrong_type["lens"]["fx_px"] = "five".into();
        assert!(serde_json::from_value::<Calibration>(wrong_type).is_err());
    }
}
