//! Tests of the table renderer: templates, means, deltas and intervals, figures.

use super::plot::heat_map_of;
use super::*;
use crate::report::heat_map::ColourScale;
use serde_json::json;

fn table() -> TableData {
    TableData {
        title: "Main results".into(),
        description: None,
        column_labels: vec!["cube_pad".into(), "cup_coaster".into()],
        column_templates: Vec::new(),
        rows: vec![
            RowData {
                label: "Real-only".into(),
                cells: vec![
                    json!({"succ": 12, "rate": 40.0}),
                    json!({"succ": 9, "rate": 30.0}),
                ],
                delta_vs: None,
            },
            RowData {
                label: "GRA".into(),
                cells: vec![
                    json!({"succ": 21, "rate": 70.0}),
                    json!({"succ": 18, "rate": 60.0}),
                ],
                delta_vs: None,
            },
        ],
        format: TableFormat {
            value: Some("{succ} / {rate:.1}".into()),
            mean: true,
            field: None,
            decimals: None,
            delta_vs: Some("Real-only".into()),
            ..TableFormat::default()
        },
    }
}

#[test]
fn markdown_has_cells_mean_and_delta() {
    let rendered = render(&table()).unwrap();
    let expected = "\
### Main results

|           | cube_pad  | cup_coaster | Mean | Δ vs Real-only |
| --------- | --------: | ----------: | ---: | -------------: |
| Real-only | 12 / 40.0 | 9 / 30.0    | 35.0 | —              |
| GRA       | 21 / 70.0 | 18 / 60.0   | 65.0 | +30.0          |
";
    assert_eq!(rendered.markdown, expected);
    assert_eq!(rendered.json["rows"][1]["delta"], json!(30.0));
}

#[test]
fn csv_and_latex_escape_what_they_must() {
    let mut t = table();
    t.rows[1].label = "GRA, 25 demos".into();
    let rendered = render(&t).unwrap();
    assert!(
        rendered
            .csv
            .contains("\n\"GRA, 25 demos\",21 / 70.0,18 / 60.0,65.0,+30.0\n"),
        "{}",
        rendered.csv
    );
    assert!(rendered.latex.contains("\\toprule"));
    assert!(
        rendered
            .latex
            .contains("cube\\_pad & cup\\_coaster & Mean & $\\Delta$ vs Real-only \\\\")
    );
}

#[test]
fn columns_have_their_own_templates_and_null_cells_are_missing() {
    let probe = json!({"l1_px_mean": 2.345, "l1_px_std": 0.5, "pos_mm": 9.26});
    let table = TableData {
        title: "Diagnostics".into(),
        description: None,
        column_labels: vec!["L1 (px)".into(), "Pos. (mm)".into()],
        column_templates: vec![
            Some("{l1_px_mean:.2} ± {l1_px_std:.2}".into()),
            Some("{pos_mm:.2}".into()),
        ],
        rows: vec![
            RowData {
                label: "Pre-trained".into(),
                cells: vec![probe.clone(), serde_json::Value::Null],
                delta_vs: None,
            },
            RowData {
                label: "GRA".into(),
                cells: vec![probe.clone(), json!({"pos_mm": null})],
                delta_vs: None,
            },
            RowData {
                label: "Real-only".into(),
                cells: vec![probe.clone(), probe],
                delta_vs: None,
            },
        ],
        format: TableFormat::default(),
    };
    let rendered = render(&table).unwrap();
    let text: Vec<_> = (0..3)
        .map(|r| rendered.json["rows"][r]["text"].clone())
        .collect();
    assert_eq!(text[0], json!(["2.35 ± 0.50", "—"]));
    assert_eq!(text[1], json!(["2.35 ± 0.50", "—"]));
    assert_eq!(text[2], json!(["2.35 ± 0.50", "9.26"]));
    assert!(
        rendered
            .latex
            .contains("Pre-trained & 2.35 $\\pm$ 0.50 & --- \\\\"),
        "{}",
        rendered.latex
    );
    assert!(
        rendered
            .markdown
            .contains("| Pre-trained | 2.35 ± 0.50 | —         |"),
        "{}",
        rendered.markdown
    );
}

fn pooled(successes: usize, trials: usize) -> serde_json::Value {
    let outcomes: Vec<u8> = (0..trials).map(|i| u8::from(i < successes)).collect();
    let seeds: Vec<u64> = (0..trials as u64).collect();
    json!({
        "succ": successes,
        "rate": 100.0 * successes as f64 / trials as f64,
        "outcomes": [outcomes],
        "trial_seeds": [seeds],
    })
}

#[test]
fn intervals_come_from_the_outcomes_and_pair_the_delta() {
    let mut t = table();
    t.format.intervals = true;
    t.format.bootstrap_resamples = Some(2000);
    t.rows[0].cells = vec![pooled(20, 100), pooled(30, 100)];
    t.rows[1].cells = vec![pooled(60, 100), pooled(70, 100)];
    let rendered = render(&t).unwrap();
    let gra = &rendered.json["rows"][1];
    assert_eq!(gra["delta"], json!(40.0));
    assert_eq!(gra["delta_excludes_zero"], json!(true));
    let text = gra["text"].clone();
    assert_eq!(text, json!(["60 / 60.0", "70 / 70.0"]));
    let line = rendered.markdown.lines().last().unwrap();
    assert!(line.contains("65.0 ["), "{line}");
    assert!(line.contains("+40.0 [+"), "{line}");
    // Other initial states cannot be paired.
    t.rows[1].cells[1]["trial_seeds"] = json!([(100..200).collect::<Vec<u64>>()]);
    assert!(render(&t).unwrap_err().contains("cannot be paired"));
    // Cells without outcomes say what to add.
    t.rows[1].cells[1] = json!({"succ": 1, "rate": 1.0});
    assert!(render(&t).unwrap_err().contains("reduce.success"));
}

#[test]
fn per_column_deltas_are_paired_in_each_column_and_drawn_as_a_diverging_heat_map() {
    let mut t = table();
    t.format.mean = false;
    t.format.intervals = true;
    t.format.deltas = DeltaPlacement::Columns;
    t.format.bootstrap_resamples = Some(2000);
    t.format.value = Some("{rate:.1}".into());
    t.rows[0].cells = vec![pooled(20, 100), pooled(50, 100)];
    t.rows[1].cells = vec![pooled(60, 100), pooled(50, 100)];
    let rendered = render(&t).unwrap();
    // No summary columns; the reference row keeps its cells, the other is written as Δs.
    let header = rendered.markdown.lines().nth(2).unwrap();
    assert!(
        header.contains("cube_pad") && !header.contains("Mean") && !header.contains('Δ'),
        "{header}"
    );
    let gra = &rendered.json["rows"][1];
    assert_eq!(gra["deltas"][0]["delta"], json!(40.0));
    assert_eq!(gra["deltas"][0]["delta_excludes_zero"], json!(true));
    assert_eq!(gra["deltas"][1]["delta"], json!(0.0));
    // Identical outcomes: every resample's difference is 0.
    assert_eq!(gra["deltas"][1]["delta_ci"], json!([0.0, 0.0]));
    assert_eq!(gra["delta_vs"], json!("Real-only"));
    let text = gra["text"].as_array().unwrap();
    assert!(
        text[0].as_str().unwrap().starts_with("+40.0 [+"),
        "{text:?}"
    );
    assert_eq!(rendered.json["rows"][0]["text"], json!(["20.0", "50.0"]));
    // Its heat map draws the Δ row only, on a scale centred on 0.
    let figure = TableFigure {
        kind: FigureKind::HeatMap,
        y_label: "method".into(),
        ..TableFigure::default()
    };
    let map = heat_map_of(&t, &rendered, &figure).unwrap();
    assert_eq!(map.rows.len(), 1);
    assert_eq!(map.rows[0].cells[0].value, Some(40.0));
    assert_eq!(map.scale, ColourScale::Diverging);
    assert_eq!(map.value_label, "Δ rate");
    assert!(
        figure_layout(&t, &rendered, &figure)
            .unwrap()
            .svg()
            .contains(">GRA</text>")
    );
    // A mean column cannot go with per-column deltas, and the check says so at plan time.
    t.format.mean = true;
    assert!(
        check_templates(&t.format, &[])
            .unwrap_err()
            .contains("drop `mean = true`")
    );
    // Unpaired trials are refused per column too.
    t.format.mean = false;
    t.rows[1].cells[1]["trial_seeds"] = json!([(100..200).collect::<Vec<u64>>()]);
    assert!(render(&t).unwrap_err().contains("cannot be paired"));
}

#[test]
fn a_heat_map_of_a_table_colours_every_row_by_its_summary_field() {
    let t = table();
    let rendered = render(&t).unwrap();
    let figure = TableFigure {
        kind: FigureKind::HeatMap,
        y_label: "method".into(),
        value_range: Some([0.0, 100.0]),
        ..TableFigure::default()
    };
    let map = heat_map_of(&t, &rendered, &figure).unwrap();
    assert_eq!(map.rows.len(), 2);
    assert_eq!(map.rows[1].cells[1].value, Some(60.0));
    assert_eq!(map.rows[1].cells[1].text, "18 / 60.0");
    assert_eq!(map.scale, ColourScale::Sequential);
    assert_eq!(map.range, Some((0.0, 100.0)));
    // The default figure kind stays out of the parameters (and so out of keys).
    let bars = serde_json::to_value(TableFigure::default()).unwrap();
    assert!(bars.get("kind").is_none() && bars.get("value_range").is_none());
}

#[test]
fn a_missing_field_is_an_error() {
    let mut t = table();
    t.rows[0].cells[0] = json!({"succ": 1});
    assert!(render(&t).unwrap_err().contains("no field `rate`"));
}
