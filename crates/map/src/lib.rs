//! Road networks loaded from OpenDRIVE (`.xodr`) files: lane geometry in f64,
//! world↔lane queries, road marks, junctions, signals, crosswalks, a lane graph and routing.
