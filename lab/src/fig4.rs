//! The paper's Fig. 4: predicted trajectories over the BEV, for a few test
//! windows, from CTRA and each learned model (its most probable mode),
//! beside the truth. The windows shown are the test windows that turn most
//! within 2 s, one per road (so the figure is not chosen by the errors).

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;
use predictor::train::{Predictions, Windows};
use vehicle_control::bev::BevConfig;

use crate::report::{ReportError, font};

/// Panels drawn.
const PANELS: usize = 4;

/// The windows of Fig. 4: on distinct roads, those whose truth ends
/// furthest to the side.
pub fn pick(windows: &Windows) -> Vec<usize> {
    let mut by_turn: Vec<usize> = (0..windows.len()).collect();
    let side = |i: usize| windows.truth(i).last().map_or(0.0, |p| p[1].abs());
    by_turn.sort_by(|a, b| side(*b).total_cmp(&side(*a)));
    let mut roads = Vec::new();
    let mut chosen = Vec::new();
    for i in by_turn {
        if !roads.contains(&windows.road[i]) {
            roads.push(windows.road[i]);
            chosen.push(i);
        }
        if chosen.len() == PANELS {
            break;
        }
    }
    chosen
}

/// Draws Fig. 4 into `path` (PNG): `predictors` are (name, predictions)
/// for every window of `windows`.
pub fn draw(
    path: &Path,
    windows: &Windows,
    predictors: &[(String, Predictions)],
) -> Result<(), ReportError> {
    font()?;
    let shown = path.display().to_string();
    let err = |reason: String| ReportError::Draw {
        path: shown.clone(),
        reason,
    };
    let root = BitMapBackend::new(path, (400 * PANELS as u32, 460)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let panels = root.split_evenly((1, PANELS));
    for (area, i) in panels.iter().zip(pick(windows)) {
        panel(area, windows, i, predictors).map_err(|e| err(e.to_string()))?;
    }
    root.present().map_err(|e| err(e.to_string()))
}

const COLOURS: [RGBColor; 4] = [
    RGBColor(230, 120, 20),
    RGBColor(67, 147, 195),
    RGBColor(120, 170, 60),
    RGBColor(200, 30, 90),
];

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    windows: &Windows,
    i: usize,
    predictors: &[(String, Predictions)],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let half = BevConfig::default().size_m / 2.0;
    let side = windows.bev_cells;
    let cell = 2.0 * half / side as f64;
    // Plotted as seen from above, forward up: horizontal −y, vertical x.
    let mut chart = ChartBuilder::on(area)
        .caption(format!("test road {}", windows.road[i]), ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(28)
        .y_label_area_size(32)
        .build_cartesian_2d(-half..half, -half..half)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("right, m")
        .y_desc("ahead, m")
        .draw()?;
    let plane = side * side;
    let bev = &windows.bev[i * 2 * plane..][..2 * plane];
    let cells = (0..plane).filter_map(|k| {
        let colour = if bev[plane + k] != 0 {
            RGBColor(40, 40, 40)
        } else if bev[k] != 0 {
            RGBColor(205, 205, 205)
        } else {
            return None;
        };
        let (row, col) = ((k / side) as f64, (k % side) as f64);
        let (x, y) = (half - row * cell, half - col * cell);
        Some(Rectangle::new(
            [(-y, x), (-(y - cell), x - cell)],
            colour.filled(),
        ))
    });
    chart.draw_series(cells)?;
    // Each line up to where it leaves the box (plotters would pin it to the edge).
    let line = |points: &[[f64; 2]]| {
        std::iter::once((0.0, 0.0))
            .chain(points.iter().map(|p| (-p[1], p[0])))
            .take_while(|(x, y)| x.abs() <= half && y.abs() <= half)
            .collect::<Vec<_>>()
    };
    chart
        .draw_series(LineSeries::new(
            line(&windows.truth(i)),
            BLACK.stroke_width(3),
        ))?
        .label("truth")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLACK.stroke_width(3)));
    for ((name, p), colour) in predictors.iter().zip(COLOURS) {
        chart
            .draw_series(LineSeries::new(line(&p.chosen[i]), colour.stroke_width(2)))?
            .label(name.as_str())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 16, y)], colour.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::LowerRight)
        .label_font(("sans-serif", 13))
        .draw()
}
