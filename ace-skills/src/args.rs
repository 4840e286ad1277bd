//! Typed arguments of the two skills, with their JSON Schema.

use ace_core::{ObjectQuery, ObjectRecord, PixelPoint, PlaceSpec, Relation, SubGoal};
use schemars::JsonSchema;
use serde::Deserialize;

use crate::ToolError;

/// An object on the table, by its id (preferred) or a description.
#[derive(Debug, Clone, PartialEq, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ObjectArg {
    /// The object's id as listed in the scene, e.g. "cube_7".
    #[serde(default)]
    pub object_id: Option<String>,
    /// A description, e.g. "the cube with the digit 7", when no id is known.
    #[serde(default)]
    pub description: Option<String>,
}

/// A side of an anchor object, as seen in the camera image.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum RelationArg {
    /// Image left of the anchor.
    LeftOf,
    /// Image right of the anchor.
    RightOf,
    /// In front of the anchor (towards the camera).
    InFrontOf,
    /// Behind the anchor.
    Behind,
}

/// Where the picked object goes: exactly one of the fields.
#[derive(Debug, Clone, PartialEq, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PlaceArg {
    /// A named zone, e.g. "slot 1", "left area".
    #[serde(default)]
    pub zone: Option<String>,
    /// Onto another object.
    #[serde(default)]
    pub onto: Option<ObjectArg>,
    /// Next to an anchor object.
    #[serde(default)]
    pub next_to: Option<ObjectArg>,
    /// Which side of `next_to`.
    #[serde(default)]
    pub relation: Option<RelationArg>,
    /// Gap between the two, in object widths (default 0.5).
    #[serde(default)]
    pub gap: Option<f32>,
    /// An image point [x, y] in pixels where the object's centre should land.
    #[serde(default)]
    pub point: Option<[f32; 2]>,
}

/// Arguments of `MaskInterface` and `PickPlace`.
#[derive(Debug, Clone, PartialEq, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SkillArgs {
    /// The object to pick.
    pub pick: ObjectArg,
    /// Where to place it.
    pub place: PlaceArg,
    /// Why this step (shown to the reviewer).
    #[serde(default)]
    pub rationale: Option<String>,
}

/// The JSON Schema of [`SkillArgs`], inlined (no `$ref`s, which some servers' grammars reject).
pub(crate) fn schema() -> serde_json::Value {
    let settings =
        schemars::generate::SchemaSettings::draft07().with(|s| s.inline_subschemas = true);
    let schema = settings
        .into_generator()
        .into_root_schema_for::<SkillArgs>();
    let mut v = serde_json::to_value(schema).unwrap_or_default();
    if let Some(o) = v.as_object_mut() {
        o.remove("$schema");
        o.remove("title");
    }
    v
}

fn object_query(
    arg: ObjectArg,
    what: &str,
    objects: &[ObjectRecord],
) -> Result<ObjectQuery, ToolError> {
    match (arg.object_id, arg.description) {
        (Some(id), description) => {
            let Some(o) = objects.iter().find(|o| o.id == id || o.answers_to(&id)) else {
                let known: Vec<&str> = objects.iter().map(|o| o.id.as_str()).collect();
                return Err(ToolError(format!(
                    "{what}: there is no object `{id}` on the table; the objects are: {}",
                    known.join(", ")
                )));
            };
            Ok(ObjectQuery::object(
                o.id.clone(),
                description.unwrap_or_else(|| o.name.clone()),
            ))
        }
        (None, Some(d)) if !d.trim().is_empty() => Ok(ObjectQuery::text(d)),
        _ => Err(ToolError(format!(
            "{what}: give `object_id` (or a `description`)"
        ))),
    }
}

impl SkillArgs {
    pub(crate) fn into_subgoal(
        self,
        step_id: &str,
        objects: &[ObjectRecord],
        zones: &[String],
    ) -> Result<SubGoal, ToolError> {
        let pick = object_query(self.pick, "pick", objects)?;
        let p = self.place;
        let given = [
            p.zone.is_some(),
            p.onto.is_some(),
            p.next_to.is_some(),
            p.point.is_some(),
        ]
        .iter()
        .filter(|b| **b)
        .count();
        if given != 1 {
            return Err(ToolError(
                "place: give exactly one of `zone`, `onto`, `next_to` (with `relation`) or `point`"
                    .into(),
            ));
        }
        let norm = |s: &str| s.trim().to_lowercase().replace(['_', '-'], " ");
        let place = if let Some(z) = p.zone {
            let Some(found) = zones.iter().find(|k| norm(k) == norm(&z)) else {
                return Err(ToolError(format!(
                    "place: there is no zone `{z}`; the zones are: {}",
                    zones.join(", ")
                )));
            };
            PlaceSpec::Zone {
                name: found.clone(),
            }
        } else if let Some(o) = p.onto {
            PlaceSpec::Onto {
                target: object_query(o, "place.onto", objects)?,
            }
        } else if let Some(a) = p.next_to {
            let relation = match p.relation.ok_or_else(|| {
                ToolError(
                    "place: `next_to` needs a `relation` (left_of, right_of, in_front_of, behind)"
                        .into(),
                )
            })? {
                RelationArg::LeftOf => Relation::LeftOf,
                RelationArg::RightOf => Relation::RightOf,
                RelationArg::InFrontOf => Relation::InFrontOf,
                RelationArg::Behind => Relation::Behind,
            };
            PlaceSpec::Relative {
                anchor: object_query(a, "place.next_to", objects)?,
                relation,
                gap: p.gap.unwrap_or(0.5),
            }
        } else if let Some([x, y]) = p.point {
            if !(x.is_finite() && y.is_finite() && x >= 0.0 && y >= 0.0) {
                return Err(ToolError(
                    "place.point: pixel coordinates must be non-negative numbers".into(),
                ));
            }
            PlaceSpec::Point {
                at: PixelPoint::new(x, y),
            }
        } else {
            unreachable!("exactly one place field was checked above")
        };
        if let (Some(a), PlaceSpec::Onto { target }) = (&pick.object_id, &place)
            && target.object_id.as_ref() == Some(a)
        {
            return Err(ToolError(
                "place: an object cannot be placed onto itself".into(),
            ));
        }
        Ok(SubGoal {
            id: step_id.to_string(),
            pick,
            place,
            rationale: self.rationale.unwrap_or_default(),
        })
    }
}
