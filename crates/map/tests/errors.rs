//! Bad input gives a clear `MapError` naming file, line and element; never a panic.

use tarmac_map::{MapError, RoadNetwork};

const STENCIL: &str = include_str!("../../../assets/maps/small/Stencil.xodr");

fn load(text: &str) -> Result<RoadNetwork, MapError> {
    RoadNetwork::from_bytes(text.as_bytes(), "test.xodr")
}

fn err(text: &str) -> String {
    load(text).expect_err("should fail").to_string()
}

#[test]
fn stencil_loads() {
    let net = load(STENCIL).unwrap();
    assert_eq!(net.roads().len(), 1);
    assert_eq!(net.driving_lanes().count(), 1);
    assert!((net.lane(net.driving_lanes().next().unwrap()).length - 21.5).abs() < 1e-9);
}

#[test]
fn missing_attribute_names_line_element_and_attribute() {
    let text = STENCIL.replace(
        r#"hdg="0.0000000000000000e+0" length="2.1500000000000000e+1""#,
        r#"length="2.1500000000000000e+1""#,
    );
    assert_eq!(
        err(&text),
        "test.xodr:9: <geometry> in road 1: missing attribute 'hdg'"
    );
}

#[test]
fn unparsable_and_non_finite_numbers() {
    let text = STENCIL.replace(r#"a="3.5000000000000000e+0""#, r#"a="3.5m""#);
    assert_eq!(
        err(&text),
        "test.xodr:26: <width> in lane -1 of road 1: attribute 'a' is not a finite number: '3.5m'"
    );
    let text = STENCIL.replace(r#"x="0.0000000000000000e+0""#, r#"x="NaN""#);
    assert!(err(&text).contains("attribute 'x' is not a finite number: 'NaN'"));
    let text = STENCIL.replace(r#"x="0.0000000000000000e+0""#, r#"x="1e300""#);
    assert!(err(&text).contains("attribute 'x' is out of range"));
    let text = STENCIL.replace(r#"<lane id="-1""#, r#"<lane id="-1.5""#);
    assert!(err(&text).contains("attribute 'id' is not an integer"));
}

#[test]
fn unknown_geometry_type() {
    let text = STENCIL.replace("<line/>", "<clothoid/>");
    assert_eq!(
        err(&text),
        "test.xodr:10: <geometry> in road 1: unknown geometry type <clothoid>"
    );
}

#[test]
fn dangling_links() {
    let text = STENCIL.replace(
        r#"junction="-1">"#,
        r#"junction="-1"><link><successor elementType="road" elementId="99" contactPoint="start"/></link>"#,
    );
    assert_eq!(
        err(&text),
        "test.xodr:4: <successor> in road 1: links to road '99', which does not exist"
    );
    let text = STENCIL.replace(
        r#"junction="-1">"#,
        r#"junction="-1"><link><predecessor elementType="junction" elementId="7"/></link>"#,
    );
    assert!(err(&text).contains("links to junction '7', which does not exist"));
    let text = STENCIL.replace(r#"junction="-1""#, r#"junction="3""#);
    assert!(err(&text).contains("belongs to junction '3', which does not exist"));
    let text = STENCIL.replace(
        "</OpenDRIVE>",
        r#"<junction id="5"><connection id="0" incomingRoad="1" connectingRoad="2" contactPoint="start"/></junction></OpenDRIVE>"#,
    );
    assert!(err(&text).contains("<connection> in junction 5: attribute 'connectingRoad' names road '2', which does not exist"));
}

#[test]
fn truncated_xml_every_cut_is_an_error_not_a_panic() {
    for cut in (0..STENCIL.len()).step_by(7) {
        let text = &STENCIL[..cut];
        if let Err(e) = load(text) {
            let msg = e.to_string();
            assert!(msg.starts_with("test.xodr"), "{msg}");
        }
    }
    let e = err(&STENCIL[..STENCIL.len() / 2]);
    assert!(
        e.starts_with("test.xodr:") && e.contains("malformed XML"),
        "{e}"
    );
}

#[test]
fn empty_and_binary_files() {
    assert!(matches!(load(""), Err(MapError::Empty { .. })));
    assert!(matches!(load("  \n "), Err(MapError::Empty { .. })));
    let bin = [0x89u8, b'P', b'N', b'G', 0, 0xff, 0xfe];
    let e = RoadNetwork::from_bytes(&bin, "x.png").unwrap_err();
    assert!(matches!(e, MapError::NotUtf8 { offset: 0, .. }), "{e}");
    assert!(e.to_string().starts_with("x.png: not UTF-8"));
    let e = RoadNetwork::from_file("/nonexistent/dir/Town99.xodr").unwrap_err();
    assert!(
        e.to_string()
            .starts_with("/nonexistent/dir/Town99.xodr: cannot read")
    );
}

#[test]
fn wrong_root_and_structural_errors() {
    assert!(err("<html/>").contains("the root element must be <OpenDRIVE>"));
    let text = STENCIL.replace(r#"<lane id="-1""#, r#"<lane id="-2""#);
    assert!(err(&text).contains("lane ids on the right must be -1, -2, -3, ...: expected -1"));
    let text = STENCIL.replace(
        r#"length="2.1500000000000000e+1" id="1""#,
        r#"length="-4" id="1""#,
    );
    assert!(err(&text).contains("<road> 1: length -4 is outside"));
    let text = STENCIL
        .replace("<planView>", "<planView/><x>")
        .replace("</planView>", "</x>");
    assert!(err(&text).contains("<planView> in road 1: no <geometry>"));
}

#[test]
fn every_shape_and_record_parses() {
    let geoms = r#"
        <geometry s="0" x="0" y="0" hdg="0" length="10"><line/></geometry>
        <geometry s="10" x="10" y="0" hdg="0" length="10"><spiral curvStart="0" curvEnd="0.02"/></geometry>
        <geometry s="20" x="0" y="0" hdg="0" length="10"><arc curvature="0.02"/></geometry>
        <geometry s="30" x="0" y="0" hdg="0" length="10"><poly3 a="0" b="0" c="0.01" d="0"/></geometry>
        <geometry s="40" x="0" y="0" hdg="0" length="10"><paramPoly3 aU="0" bU="1" cU="0" dU="0" aV="0" bV="0" cV="0.01" dV="0" pRange="arcLength"/></geometry>
        <geometry s="50" x="0" y="0" hdg="0" length="10"><paramPoly3 aU="0" bU="10" cU="0" dU="0" aV="0" bV="0" cV="1" dV="0" pRange="normalized"/></geometry>"#;
    let text = STENCIL
        .replace(r#"length="2.1500000000000000e+1" id="1""#, r#"length="60" id="1""#)
        .replace(
            r#"<geometry s="0.0000000000000000e+0" x="0.0000000000000000e+0" y="0.0000000000000000e+0" hdg="0.0000000000000000e+0" length="2.1500000000000000e+1">
                <line/>
            </geometry>"#,
            geoms,
        );
    let net = load(&text).unwrap();
    assert_eq!(net.roads()[0].geometries.len(), 6);
    let id = net.driving_lanes().next().unwrap();
    assert!(net.lane(id).length > 59.0);
}

#[test]
fn extreme_lane_ids_in_links_are_ignored_not_a_panic() {
    let text = STENCIL.replace(
        r#"<lane id="-1" type="driving" level="false">"#,
        r#"<lane id="-1" type="driving" level="false"><link><predecessor id="-2147483648"/><successor id="2147483647"/></link>"#,
    );
    let net = load(&text).unwrap();
    let id = net.driving_lanes().next().unwrap();
    assert!(net.successors(id).is_empty() && net.predecessors(id).is_empty());
    assert!(
        net.lane_id(tarmac_map::LaneRef {
            road: 0,
            section: 0,
            lane: i32::MIN
        })
        .is_none()
    );
}

#[test]
fn huge_networks_are_refused() {
    // 100 km of road with 60 lanes would need 12 million samples.
    let lanes: String = (1..=60)
        .map(|i| format!(r#"<lane id="-{i}" type="driving"><width sOffset="0" a="3" b="0" c="0" d="0"/></lane>"#))
        .collect();
    let text = format!(
        r#"<OpenDRIVE><header revMajor="1" revMinor="4"/><road id="1" length="100000" junction="-1"><planView><geometry s="0" x="0" y="0" hdg="0" length="100000"><line/></geometry></planView><lanes><laneSection s="0"><right>{lanes}</right></laneSection></lanes></road></OpenDRIVE>"#
    );
    let e = err(&text);
    assert!(e.starts_with("test.xodr: network too large"), "{e}");
}

#[test]
fn a_file_without_header_or_roads_is_no_network() {
    let e = err("<OpenDRIVE></OpenDRIVE>");
    assert_eq!(e, "test.xodr:1: <OpenDRIVE>: missing <header>");
    let e = err(r#"<OpenDRIVE><header revMajor="1" revMinor="4"/></OpenDRIVE>"#);
    assert_eq!(
        e,
        "test.xodr:1: <OpenDRIVE>: no <road>: the file holds no road network"
    );
    let text = STENCIL.replace("<header", "<notheader");
    assert!(err(&text).contains("missing <header>"), "{}", err(&text));
}

#[test]
fn a_lane_section_off_its_road_is_named_with_its_line() {
    let line = STENCIL
        .lines()
        .position(|l| l.contains("<laneSection"))
        .unwrap()
        + 1;
    let text = STENCIL.replacen(
        r#"<laneSection s="0.0000000000000000e+0""#,
        r#"<laneSection s="-1e9""#,
        1,
    );
    assert_ne!(text, STENCIL);
    let e = err(&text);
    assert!(
        e.starts_with(&format!(
            "test.xodr:{line}: <laneSection> in road 1: attribute 's' = -1000000000 is outside"
        )),
        "{e}"
    );
}
