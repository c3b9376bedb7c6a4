//! The scenario-file form of a [`Fault`]: one flat table holding the window
//! keys (`start_s`, `end_s`, `intensity`) beside `kind` and the kind's
//! parameters.
//!
//! serde's `flatten` would express this but silently drops
//! `deny_unknown_fields`, so deserialisation takes the window keys out of the
//! table on the fly and hands the rest to [`FaultEffect`], whose kinds refuse
//! unknown keys.

use std::fmt;

use serde::de::{self, DeserializeSeed, IntoDeserializer, MapAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::{Fault, FaultEffect};

impl Serialize for Fault {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        #[derive(Serialize)]
        struct Flat<'a> {
            start_s: f64,
            end_s: f64,
            intensity: f64,
            #[serde(flatten)]
            effect: &'a FaultEffect,
        }
        Flat {
            start_s: self.start_s,
            end_s: self.end_s,
            intensity: self.intensity,
            effect: &self.effect,
        }
        .serialize(serializer)
    }
}

impl<'de> Deserialize<'de> for Fault {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        deserializer.deserialize_map(FaultVisitor)
    }
}

struct FaultVisitor;

impl<'de> Visitor<'de> for FaultVisitor {
    type Value = Fault;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a fault table with kind, start_s, end_s, intensity and the kind's parameters")
    }

    fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<Fault, A::Error> {
        let mut window = WindowKeys::default();
        let effect = FaultEffect::deserialize(WithoutWindow {
            map,
            window: &mut window,
        })?;
        Ok(Fault {
            start_s: window
                .start_s
                .ok_or_else(|| de::Error::missing_field("start_s"))?,
            end_s: window
                .end_s
                .ok_or_else(|| de::Error::missing_field("end_s"))?,
            intensity: window.intensity.unwrap_or(1.0),
            effect,
        })
    }
}

/// The window keys found so far.
#[derive(Default)]
struct WindowKeys {
    start_s: Option<f64>,
    end_s: Option<f64>,
    intensity: Option<f64>,
}

/// The fault's table less its window keys, which are stored in `window` as
/// they go by; both a map and a deserializer of that map.
struct WithoutWindow<'w, A> {
    map: A,
    window: &'w mut WindowKeys,
}

impl<'de, A: MapAccess<'de>> Deserializer<'de> for WithoutWindow<'_, A> {
    type Error = A::Error;

    fn deserialize_any<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, A::Error> {
        visitor.visit_map(self)
    }

    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string
        bytes byte_buf option unit unit_struct newtype_struct seq tuple
        tuple_struct map struct enum identifier ignored_any
    }
}

impl<'de, A: MapAccess<'de>> MapAccess<'de> for WithoutWindow<'_, A> {
    type Error = A::Error;

    fn next_key_seed<K: DeserializeSeed<'de>>(
        &mut self,
        seed: K,
    ) -> Result<Option<K::Value>, A::Error> {
        while let Some(key) = self.map.next_key::<String>()? {
            let (name, slot) = match key.as_str() {
                "start_s" => ("start_s", &mut self.window.start_s),
                "end_s" => ("end_s", &mut self.window.end_s),
                "intensity" => ("intensity", &mut self.window.intensity),
                _ => return seed.deserialize(key.into_deserializer()).map(Some),
            };
            if slot.is_some() {
                return Err(de::Error::duplicate_field(name));
            }
            *slot = Some(self.map.next_value()?);
        }
        Ok(None)
    }

    fn next_value_seed<V: DeserializeSeed<'de>>(&mut self, seed: V) -> Result<V::Value, A::Error> {
        self.map.next_value_seed(seed)
    }
}

#[cfg(test)]
mod tests {
    use super::super::{
        FaultSchedule, ImuDropoutParams, LightingMode, LightingParams, OccluderParams,
    };
    use super::*;

    /// A scenario's `[[faults]]` tables, as the scenario parser sees them.
    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct File {
        #[serde(default)]
        faults: FaultSchedule,
    }

    fn parse(text: &str) -> Result<FaultSchedule, String> {
        toml::from_str::<File>(text)
            .map(|file| file.faults)
            .map_err(|e| e.to_string())
    }

    const EVERY_KIND: &str = r#"
        [[faults]]
        kind = "imu_dropout"
        start_s = 20.0
        end_s = 22.0
        intensity = 1.0
        burst_s = 0.1

        [[faults]]
        kind = "lighting"
        start_s = 30
        end_s = 40.0
        intensity = 0.8
        mode = "flicker"
        frequency_hz = 5.0
        light = 2

        [[faults]]
        kind = "motion_blur"
        start_s = 1.0
        end_s = 2.0

        [[faults]]
        kind = "occluder"
        start_s = 3.0
        end_s = 6.0
        intensity = 0.5
        path_m = [[0.0, 0.0], [1.0, 1.5]]

        [[faults]]
        kind = "frame_drop"
        start_s = 3.0
        end_s = 4.0
        intensity = 0.5

        [[faults]]
        kind = "camera_imu_time_offset"
        start_s = 3.0
        end_s = 4.0
        max_offset_ms = -10.0

        [[faults]]
        kind = "extrinsic_error"
        start_s = 0.0
        end_s = 60.0
        rotation_deg = [1.0, 0.0, -2.0]
        translation_m = [0.01, 0.0, 0.0]

        [[faults]]
        kind = "imu_saturation"
        start_s = 5.0
        end_s = 6.0

        [[faults]]
        kind = "imu_bias_jump"
        start_s = 5.0
        end_s = 6.0
        gyro_rad_s = [0.01, 0.0, 0.0]

        [[faults]]
        kind = "image_noise"
        start_s = 5.0
        end_s = 6.0
        max_read_noise_factor = 4.0
    "#;

    #[test]
    fn scenario_faults_parse_with_defaults_and_every_kind() {
        let schedule = parse(EVERY_KIND).expect("every kind parses");
        let kinds: Vec<&str> = schedule.faults.iter().map(Fault::kind).collect();
        assert_eq!(
            kinds,
            [
                "imu_dropout",
                "lighting",
                "motion_blur",
                "occluder",
                "frame_drop",
                "camera_imu_time_offset",
                "extrinsic_error",
                "imu_saturation",
                "imu_bias_jump",
                "image_noise"
            ]
        );
        assert_eq!(
            schedule.faults[0].effect,
            FaultEffect::ImuDropout(ImuDropoutParams { burst_s: Some(0.1) })
        );
        let lighting = &schedule.faults[1];
        assert_eq!((lighting.start_s, lighting.end_s), (30.0, 40.0));
        assert_eq!(
            lighting.effect,
            FaultEffect::Lighting(LightingParams {
                mode: LightingMode::Flicker,
                frequency_hz: Some(5.0),
                light: Some(2)
            })
        );
        // Omitted intensity is 1; omitted parameters take their defaults.
        assert_eq!(schedule.faults[2].intensity, 1.0);
        assert_eq!(
            schedule.faults[2].effect,
            FaultEffect::MotionBlur(Default::default())
        );
        assert_eq!(
            schedule.faults[3].effect,
            FaultEffect::Occluder(OccluderParams {
                path_m: Some(vec![[0.0, 0.0], [1.0, 1.5]]),
                ..OccluderParams::default()
            })
        );
        schedule.validate(60.0, 3).expect("the example is valid");
    }

    #[test]
    fn serialised_schedule_parses_back_identically() {
        let schedule = parse(EVERY_KIND).expect("parses");
        let text = toml::to_string(&File {
            faults: schedule.clone(),
        })
        .expect("serialises");
        assert!(text.contains("[[faults]]"), "{text}");
        assert_eq!(parse(&text), Ok(schedule), "{text}");
    }

    #[test]
    fn empty_or_missing_faults_give_an_empty_schedule() {
        assert_eq!(parse(""), Ok(FaultSchedule::default()));
        assert_eq!(parse("faults = []"), Ok(FaultSchedule::default()));
    }

    #[test]
    fn unknown_kinds_and_keys_are_refused_by_name() {
        let cases = [
            (
                "unknown kind",
                "[[faults]]\nkind = \"earthquake\"\nstart_s = 1.0\nend_s = 2.0\n",
                "earthquake",
            ),
            (
                "unknown key",
                "[[faults]]\nkind = \"imu_dropout\"\nstart_s = 1.0\nend_s = 2.0\nburst = 0.1\n",
                "unknown field `burst`",
            ),
            (
                "another kind's key",
                "[[faults]]\nkind = \"frame_drop\"\nstart_s = 1.0\nend_s = 2.0\nburst_s = 0.1\n",
                "unknown field `burst_s`",
            ),
            (
                "unknown lighting mode",
                "[[faults]]\nkind = \"lighting\"\nstart_s = 1.0\nend_s = 2.0\nmode = \"strobe\"\n",
                "strobe",
            ),
            (
                "missing kind",
                "[[faults]]\nstart_s = 1.0\nend_s = 2.0\n",
                "kind",
            ),
            (
                "missing end",
                "[[faults]]\nkind = \"frame_drop\"\nstart_s = 1.0\n",
                "missing field `end_s`",
            ),
            (
                "duplicate start",
                "[[faults]]\nkind = \"frame_drop\"\nstart_s = 1.0\nstart_s = 2.0\nend_s = 3.0\n",
                "start_s",
            ),
            (
                "start not a number",
                "[[faults]]\nkind = \"frame_drop\"\nstart_s = \"soon\"\nend_s = 3.0\n",
                "soon",
            ),
        ];
        for (what, text, needle) in cases {
            let err = parse(text).expect_err(what);
            assert!(err.contains(needle), "{what}: {err}");
        }
    }
}
