use super::*;
use ace_core::{ObjectRecord, Outcome, PlaceSpec, StepReport};

fn objects() -> Vec<ObjectRecord> {
    ["cube_3", "cube_plus", "cube_4"]
        .iter()
        .map(|id| ObjectRecord {
            id: id.to_string(),
            name: id.replace("cube_", "") + " cube",
            ..Default::default()
        })
        .collect()
}

fn zones() -> Vec<String> {
    vec!["slot 1".into(), "slot 2".into(), "left area".into()]
}

#[test]
fn schemas_are_inline_objects() {
    let specs = tool_specs();
    assert_eq!(specs.len(), 2);
    let p = &specs[0].parameters;
    assert_eq!(p["type"], "object");
    assert!(p["properties"]["pick"].is_object() && p["properties"]["place"].is_object());
    assert!(!p.to_string().contains("$ref"), "{p}");
    assert_eq!(specs[1].to_openai()["function"]["name"], "PickPlace");
}

#[test]
fn a_good_call_becomes_a_subgoal() {
    let c = parse_call(
        "PickPlace",
        r#" {"pick": {"object_id": "cube_3"}, "place": {"zone": "slot_1"}} "#,
        "s1",
        &objects(),
        &zones(),
    )
    .unwrap();
    assert_eq!(c.skill, SkillName::PickPlace);
    assert_eq!(c.goal.pick.object_id.as_deref(), Some("cube_3"));
    assert_eq!(
        c.goal.place,
        PlaceSpec::Zone {
            name: "slot 1".into()
        }
    );
    let c = parse_call("MaskInterface", r#"{"pick": {"object_id": "cube_4"}, "place": {"next_to": {"object_id": "cube_3"}, "relation": "right_of"}}"#, "s2", &objects(), &zones()).unwrap();
    assert!(matches!(c.goal.place, PlaceSpec::Relative { .. }));
}

#[test]
fn bad_calls_become_messages_for_the_model() {
    let cases = [
        ("Pick", r#"{}"#, "unknown tool"),
        ("PickPlace", r#"{"pick": "#, "not valid"),
        (
            "PickPlace",
            r#"{"pick": {"object_id": "cube_12"}, "place": {"zone": "slot 1"}}"#,
            "no object `cube_12`",
        ),
        (
            "PickPlace",
            r#"{"pick": {"object_id": "cube_3"}, "place": {"zone": "slot 9"}}"#,
            "no zone `slot 9`",
        ),
        (
            "PickPlace",
            r#"{"pick": {"object_id": "cube_3"}, "place": {}}"#,
            "exactly one",
        ),
        (
            "PickPlace",
            r#"{"pick": {"object_id": "cube_3"}, "place": {"zone": "slot 1", "point": [1, 2]}}"#,
            "exactly one",
        ),
        (
            "PickPlace",
            r#"{"pick": {"object_id": "cube_3"}, "place": {"next_to": {"object_id": "cube_4"}}}"#,
            "needs a `relation`",
        ),
        (
            "PickPlace",
            r#"{"pick": {"object_id": "cube_3"}, "place": {"onto": {"object_id": "cube_3"}}}"#,
            "onto itself",
        ),
        (
            "PickPlace",
            r#"{"pick": {}, "place": {"zone": "slot 1"}}"#,
            "give `object_id`",
        ),
        (
            "PickPlace",
            r#"{"pick": {"object_id": "cube_3"}, "place": {"zone": "slot 1"}, "speed": 3}"#,
            "unknown field",
        ),
        (
            "PickPlace",
            r#"{"pick": {"object_id": "cube_3"}, "place": {"point": [-1, 5]}}"#,
            "non-negative",
        ),
    ];
    for (name, args, want) in cases {
        let e = parse_call(name, args, "s", &objects(), &zones()).unwrap_err();
        assert!(e.0.contains(want), "{name} {args}: {e}");
    }
}

#[test]
fn reports_read_well() {
    let r = StepReport {
        step_id: "s1".into(),
        description: "pick 3, place into slot 1".into(),
        outcome: Outcome::Rejected {
            feedback: "use the 5".into(),
        },
        attempt: 1,
        ticks: 0,
        grounding_score: 0.9,
    };
    let s = render_report(&r);
    let v: serde_json::Value = serde_json::from_str(&s).unwrap();
    assert_eq!(v["outcome"], "rejected");
    assert!(v["advice"].as_str().unwrap().contains("use the 5"));
}
