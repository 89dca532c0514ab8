//! The per-step record of a foraging run and its CSV rendering.
//!
//! Data only: the loop that fills it is [`crate::trial`]; the CLI writes the strings to files.

use serde::{Deserialize, Serialize};

use crate::ethogram::CHANNEL_COUNT;

/// Something that happened to a cylinder during a step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum ForagingEvent {
    /// The gripper took hold of this cylinder.
    Pickup { cylinder: usize },
    /// This cylinder was released inside a corner region (a deposit: hunger drops).
    Deposit {
        cylinder: usize,
        corner: usize,
        position: [f64; 2],
    },
    /// This cylinder was released outside every corner region (not a deposit).
    ReleaseElsewhere { cylinder: usize, position: [f64; 2] },
}

impl ForagingEvent {
    /// A short name for tables: `pickup`, `deposit`, `release`.
    pub fn name(&self) -> &'static str {
        match self {
            ForagingEvent::Pickup { .. } => "pickup",
            ForagingEvent::Deposit { .. } => "deposit",
            ForagingEvent::ReleaseElsewhere { .. } => "release",
        }
    }

    /// The cylinder concerned.
    pub fn cylinder(&self) -> usize {
        match *self {
            ForagingEvent::Pickup { cylinder }
            | ForagingEvent::Deposit { cylinder, .. }
            | ForagingEvent::ReleaseElsewhere { cylinder, .. } => cylinder,
        }
    }
}

/// An event with the step and time it happened.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TimedEvent {
    pub step: usize,
    /// Seconds from the start of the run (the start of the step).
    pub time: f64,
    pub event: ForagingEvent,
}

/// The four perceptual signals of a step (±1), as the loop saw them.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PerceptRecord {
    pub wall: f64,
    pub cylinder: f64,
    pub corner: f64,
    pub gripper: f64,
}

/// One control step of a foraging run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ForagingTraceStep {
    /// Step index from 0.
    pub step: usize,
    /// Seconds at the start of the step (`step · dt`).
    pub time: f64,
    /// The selected channel (0..5), `None` when nothing was selected.
    pub selected: Option<usize>,
    /// Raw salience of each channel (the weighted sums, before the input mapping).
    pub saliences: [f64; CHANNEL_COUNT],
    /// GPi output of each channel after this step's update.
    pub gpi: [f64; CHANNEL_COUNT],
    pub fear: f64,
    pub hunger: f64,
    pub percepts: PerceptRecord,
    /// Pose at the start of the step: metres, radians.
    pub x: f64,
    pub y: f64,
    pub heading: f64,
    /// Wheel command applied (speed units).
    pub left: f64,
    pub right: f64,
    /// Events of the step (pickup, deposit, release elsewhere).
    pub events: Vec<ForagingEvent>,
}

/// The trace as CSV: one header line, one line per step.
///
/// Columns: `step,time_s,selected` (1–5 = channel, 6 = None, as the paper's ethogram codes them),
/// `salience_1..5`, `gpi_1..5`, `fear,hunger`, `wall_detect,cylinder_detect,corner_detect,
/// gripper_status`, `x_m,y_m,heading_rad,left,right`, and `events` (`;`-separated
/// `pickup:<cylinder>`, `deposit:<cylinder>@corner<k>`, `release:<cylinder>`, empty if none).
pub fn trace_to_csv(trace: &[ForagingTraceStep]) -> String {
    let mut header = vec![
        "step".to_owned(),
        "time_s".to_owned(),
        "selected".to_owned(),
    ];
    header.extend((1..=CHANNEL_COUNT).map(|k| format!("salience_{k}")));
    header.extend((1..=CHANNEL_COUNT).map(|k| format!("gpi_{k}")));
    header.extend(
        [
            "fear",
            "hunger",
            "wall_detect",
            "cylinder_detect",
            "corner_detect",
            "gripper_status",
            "x_m",
            "y_m",
            "heading_rad",
            "left",
            "right",
            "events",
        ]
        .map(str::to_owned),
    );
    let mut rows = vec![header];
    for s in trace {
        let selected = s.selected.map_or(CHANNEL_COUNT + 1, |k| k + 1);
        let mut row = vec![s.step.to_string(), s.time.to_string(), selected.to_string()];
        row.extend(s.saliences.iter().chain(s.gpi.iter()).map(f64::to_string));
        let p = &s.percepts;
        row.extend([
            s.fear.to_string(),
            s.hunger.to_string(),
            p.wall.to_string(),
            p.cylinder.to_string(),
            p.corner.to_string(),
            p.gripper.to_string(),
        ]);
        row.extend([s.x, s.y, s.heading, s.left, s.right].map(|v| v.to_string()));
        let events: Vec<String> = s
            .events
            .iter()
            .map(|e| match e {
                ForagingEvent::Pickup { cylinder } => format!("pickup:{cylinder}"),
                ForagingEvent::Deposit {
                    cylinder, corner, ..
                } => format!("deposit:{cylinder}@corner{corner}"),
                ForagingEvent::ReleaseElsewhere { cylinder, .. } => format!("release:{cylinder}"),
            })
            .collect();
        row.push(events.join(";"));
        rows.push(row);
    }
    csv_text(rows)
}

/// `rows` (the header first) as CSV text, `\n` after each line, a field quoted only when it
/// holds a comma, a quote or a line break. Every row has as many fields as the header.
pub(crate) fn csv_text(rows: Vec<Vec<String>>) -> String {
    let mut writer = csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(Vec::new());
    for row in rows {
        // Writing into memory cannot fail, and every caller builds rows of the header's width.
        writer
            .write_record(&row)
            .expect("a CSV row of the header's width, written to memory");
    }
    let bytes = writer
        .into_inner()
        .expect("a CSV writer flushes into memory");
    String::from_utf8(bytes).expect("CSV of UTF-8 fields is UTF-8")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_has_one_line_per_step_and_codes_none_as_six() {
        let step =
            |i: usize, selected: Option<usize>, events: Vec<ForagingEvent>| ForagingTraceStep {
                step: i,
                time: i as f64 * 0.5,
                selected,
                saliences: [0.1, 0.2, 0.3, 0.4, 0.5],
                gpi: [0.0, 0.2, 0.2, 0.2, 0.2],
                fear: 0.9,
                hunger: 0.1,
                percepts: PerceptRecord {
                    wall: -1.0,
                    cylinder: 1.0,
                    corner: -1.0,
                    gripper: -1.0,
                },
                x: 0.5,
                y: 0.25,
                heading: 0.0,
                left: 1.0,
                right: -1.0,
                events,
            };
        let trace = vec![
            step(0, Some(0), vec![]),
            step(1, None, vec![ForagingEvent::Pickup { cylinder: 2 }]),
            step(
                2,
                Some(4),
                vec![ForagingEvent::Deposit {
                    cylinder: 2,
                    corner: 3,
                    position: [0.0, 1.0],
                }],
            ),
        ];
        let csv = trace_to_csv(&trace);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 4);
        let columns = lines[0].split(',').count();
        assert_eq!(columns, 3 + 5 + 5 + 2 + 4 + 5 + 1);
        for line in &lines[1..] {
            assert_eq!(line.split(',').count(), columns, "{line}");
        }
        assert!(lines[1].starts_with("0,0,1,0.1,"));
        assert!(lines[1].ends_with(",1,-1,"));
        assert!(lines[2].starts_with("1,0.5,6,"));
        assert!(lines[2].ends_with(",pickup:2"));
        assert!(lines[3].ends_with(",deposit:2@corner3"));
    }
}
