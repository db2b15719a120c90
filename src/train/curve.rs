//! The training curve: mean training loss (and its parts) and validation F1 (overall and per level) per epoch,
//! two panels drawn with the report's plotting style, as SVG and as PNG (the same chart code on both backends).

use anyhow::Result;
use plotters::coord::Shift;
use plotters::prelude::*;
use scenes::OcclusionLevel;

use super::epoch_record::EpochRecord;
use super::raster::{RasterBackend, RgbCanvas};
use crate::report::plots::{draw_series_legend, level_color, plot_err, FONT};

/// Size of the training curve, pixels (both files).
pub const CURVE_SIZE_PX: (u32, u32) = (900, 380);

/// The SVG of `history`; the best epoch (1-based, 0: none) is marked on the F1 panel.
pub fn training_curve_svg(history: &[EpochRecord], best_epoch: usize) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, CURVE_SIZE_PX).into_drawing_area();
        draw_curve(&root, history, best_epoch)?;
    }
    Ok(svg)
}

/// The same chart as [`training_curve_svg`], rasterised: PNG bytes of [`CURVE_SIZE_PX`] (same history, same
/// bytes).
pub fn training_curve_png(history: &[EpochRecord], best_epoch: usize) -> Result<Vec<u8>> {
    let mut canvas = RgbCanvas::new(CURVE_SIZE_PX.0, CURVE_SIZE_PX.1);
    {
        let root = RasterBackend::new(&mut canvas).into_drawing_area();
        draw_curve(&root, history, best_epoch)?;
    }
    crate::report::preview::encode_png(canvas.width, canvas.height, &canvas.rgb)
}

/// Both panels on `root`: loss parts per epoch (left), validation F1 overall and per level with the best epoch
/// circled (right).
fn draw_curve<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    history: &[EpochRecord],
    best_epoch: usize,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    {
        root.fill(&WHITE).map_err(plot_err)?;
        let (left, right) = root.split_horizontally(450);
        let epochs = history.len().max(1) as f64;
        let max_loss = history.iter().map(|h| f64::from(h.losses.loss)).fold(0.0, f64::max).max(1e-3) * 1.1;

        let mut chart = ChartBuilder::on(&left)
            .caption("Training loss per epoch", (FONT, 17))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(48)
            .build_cartesian_2d(0.5f64..epochs + 0.5, 0f64..max_loss)
            .map_err(plot_err)?;
        chart.configure_mesh().x_desc("epoch").y_desc("mean loss").label_style((FONT, 12)).draw().map_err(plot_err)?;
        type Part = (&'static str, RGBColor, fn(&EpochRecord) -> f32);
        let parts: [Part; 4] = [
            ("total", RGBColor(0x22, 0x22, 0x22), |h| h.losses.loss),
            ("focal", RGBColor(0x44, 0x77, 0xaa), |h| h.losses.focal),
            ("centerness", RGBColor(0xee, 0x99, 0x33), |h| h.losses.centerness),
            ("box 1−IoU", RGBColor(0x66, 0xaa, 0x55), |h| h.losses.bbox),
        ];
        for (name, color, get) in parts {
            let pts: Vec<(f64, f64)> = history.iter().map(|h| (h.epoch as f64, f64::from(get(h)))).collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), color.stroke_width(2)))
                .map_err(plot_err)?
                .label(name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
            chart.draw_series(pts.iter().map(|&p| Circle::new(p, 3, color.filled()))).map_err(plot_err)?;
        }
        draw_series_legend(&mut chart, SeriesLabelPosition::MiddleRight, 12)?;

        let mut chart = ChartBuilder::on(&right)
            .caption("Validation F1 per epoch", (FONT, 17))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(48)
            .build_cartesian_2d(0.5f64..epochs + 0.5, 0f64..1.05)
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .x_desc("epoch")
            .y_desc("F1 at the best score threshold")
            .label_style((FONT, 12))
            .draw()
            .map_err(plot_err)?;
        let mut series: Vec<(String, Vec<(f64, f64)>)> =
            vec![("overall".into(), history.iter().map(|h| (h.epoch as f64, h.val_f1)).collect())];
        for l in OcclusionLevel::SCORED {
            let pts =
                history.iter().filter_map(|h| h.val_f1_levels.get(l.name()).map(|&f| (h.epoch as f64, f))).collect();
            series.push((l.name().to_string(), pts));
        }
        for (name, pts) in series {
            let color = level_color(&name);
            let width = if name == "overall" { 3 } else { 2 };
            chart
                .draw_series(LineSeries::new(pts.clone(), color.stroke_width(width)))
                .map_err(plot_err)?
                .label(name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(width)));
            chart.draw_series(pts.iter().map(|&p| Circle::new(p, 3, color.filled()))).map_err(plot_err)?;
        }
        if let Some(best) = history.iter().find(|h| h.epoch == best_epoch) {
            chart
                .draw_series(std::iter::once(Circle::new((best.epoch as f64, best.val_f1), 7, BLACK.stroke_width(2))))
                .map_err(plot_err)?
                .label(format!("best: epoch {} (F1 {:.3})", best.epoch, best.val_f1))
                .legend(|(x, y)| Circle::new((x + 9, y), 5, BLACK.stroke_width(2)));
        }
        draw_series_legend(&mut chart, SeriesLabelPosition::LowerRight, 12)?;
        root.present().map_err(plot_err)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use learned::fcaf3d::LossFigures;

    use super::*;

    fn record(epoch: usize, loss: f32, f1: f64) -> EpochRecord {
        let mut levels = std::collections::BTreeMap::new();
        for (i, l) in OcclusionLevel::SCORED.iter().enumerate() {
            levels.insert(l.name().to_string(), f1 / (i + 1) as f64);
        }
        EpochRecord {
            epoch,
            lr: 1e-3,
            losses: LossFigures {
                loss,
                focal: loss / 2.0,
                centerness: loss / 4.0,
                bbox: loss / 4.0,
                seg: 0.0,
                vote: 0.0,
            },
            positives_per_box: 10.0,
            val_threshold: 0.3,
            val_f1: f1,
            val_f1_levels: levels,
            scenes_per_s: 1.0,
            val_s: 1.0,
        }
    }

    #[test]
    fn training_curve_png_decodes_at_its_size_and_is_deterministic() {
        let history = vec![record(1, 2.0, 0.2), record(2, 1.5, 0.5), record(3, 1.2, 0.4)];
        let png = training_curve_png(&history, 2).expect("png");
        let img = image::load_from_memory(&png).expect("decode").to_rgb8();
        assert_eq!(img.dimensions(), CURVE_SIZE_PX);
        // Something besides the white background was drawn: the loss line's dark total and the axes.
        let dark = img.pixels().filter(|p| p.0.iter().all(|&c| c < 0x40)).count();
        assert!(dark > 1000, "{dark} dark pixels");
        assert_eq!(png, training_curve_png(&history, 2).expect("png"));
        assert_ne!(png, training_curve_png(&history, 3).expect("png"), "the best-epoch mark is drawn");
    }
}
