//! The LSTM surrogate: PyTorch layout and gate order, the model file, windows, scaling, and a
//! tiny training run that learns. (The shipped model's quality is checked in `shipped_lstm.rs`.)
//! Several tests compare with, or start from, the network in burn.
use std::collections::HashMap;

use catheter_core::log::{Sample, TrialLog};
use catheter_core::rig::ServoCommand;
use catheter_core::surrogate::windows::{push_window, WindowSet};
use catheter_core::surrogate::{weights, NetConfig, Scaling, Surrogate, WINDOW};
use catheter_train::{cpu_device, LstmNet};
use safetensors::tensor::{Dtype, TensorView};

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// Identity scaling: inputs and outputs pass through unchanged.
fn unit_scaling() -> Scaling {
    Scaling { input_min_deg: [0.0; 3], input_max_deg: [1.0; 3], output_min_mm: [0.0; 2], output_max_mm: [1.0; 2] }
}

/// A PyTorch-style state dict for hidden size 1 written by hand, gate rows in the order
/// i, f, g, o, each with a distinct value so that a swapped gate changes the answer.
fn hand_file() -> Vec<u8> {
    let h = 1usize;
    let t: Vec<(String, Vec<usize>, Vec<f32>)> = vec![
        // layer 0: rows i, f, g, o; input weights on (Servo1, Servo2, Servo3).
        ("lstm.weight_ih_l0".into(), vec![4, 3], vec![0.5, 0.0, 0.0, -0.3, 0.2, 0.0, 0.8, 0.0, 0.1, 0.0, 0.0, 0.4]),
        ("lstm.weight_hh_l0".into(), vec![4, h], vec![0.1, 0.2, 0.3, 0.4]),
        ("lstm.bias_ih_l0".into(), vec![4], vec![0.05, 0.6, -0.1, 0.2]),
        ("lstm.bias_hh_l0".into(), vec![4], vec![0.0, 0.1, 0.0, -0.05]),
        ("lstm.weight_ih_l1".into(), vec![4, h], vec![0.7, -0.2, 0.9, 0.3]),
        ("lstm.weight_hh_l1".into(), vec![4, h], vec![-0.1, 0.05, 0.2, 0.1]),
        ("lstm.bias_ih_l1".into(), vec![4], vec![0.1, 0.2, 0.3, 0.4]),
        ("lstm.bias_hh_l1".into(), vec![4], vec![0.0, 0.0, 0.0, 0.0]),
        ("fc.weight".into(), vec![2, h], vec![2.0, -1.5]),
        ("fc.bias".into(), vec![2], vec![0.25, 0.5]),
    ];
    let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = t.into_iter().map(|(n, s, v)| (n, s, v.iter().flat_map(|x| x.to_le_bytes()).collect())).collect();
    let views: Vec<(String, TensorView<'_>)> = bytes.iter().map(|(n, s, b)| (n.clone(), TensorView::new(Dtype::F32, s.clone(), b).unwrap())).collect();
    let mut meta = HashMap::new();
    meta.insert("scaling".to_string(), serde_json::to_string(&unit_scaling()).unwrap());
    safetensors::serialize(views, Some(meta)).unwrap()
}

/// PyTorch's LSTM cell for hidden size 1: `w` rows are (i, f, g, o).
fn cell(x: &[f64], h: f64, c: f64, wih: &[&[f64]; 4], whh: [f64; 4], b: [f64; 4]) -> (f64, f64) {
    let pre: Vec<f64> = (0..4).map(|g| wih[g].iter().zip(x).map(|(w, x)| w * x).sum::<f64>() + whh[g] * h + b[g]).collect();
    let c = sigmoid(pre[1]) * c + sigmoid(pre[0]) * pre[2].tanh();
    (sigmoid(pre[3]) * c.tanh(), c)
}

#[test]
fn gate_order_and_names_follow_pytorch() {
    let (model, _) = weights::from_bytes(&hand_file(), None).unwrap();
    // Two steps, so the recurrent weights and the cell state take part.
    let xs = [[0.3, 0.8, 0.5], [0.9, 0.1, 0.7]];
    let (mut h0, mut c0, mut h1, mut c1) = (0.0, 0.0, 0.0, 0.0);
    let mut want = [0.0; 2];
    for x in &xs {
        (h0, c0) = cell(x, h0, c0, &[&[0.5, 0.0, 0.0], &[-0.3, 0.2, 0.0], &[0.8, 0.0, 0.1], &[0.0, 0.0, 0.4]], [0.1, 0.2, 0.3, 0.4], [0.05, 0.7, -0.1, 0.15]);
        (h1, c1) = cell(&[h0], h1, c1, &[&[0.7], &[-0.2], &[0.9], &[0.3]], [-0.1, 0.05, 0.2, 0.1], [0.1, 0.2, 0.3, 0.4]);
        want = [2.0 * h1 + 0.25, -1.5 * h1 + 0.5];
    }
    let mut state = model.zero_state();
    let mut got = [0.0; 2];
    for x in &xs {
        got = model.step_scaled(model.scaling.input_raw(*x), &mut state);
    }
    for k in 0..2 {
        assert!((got[k] - want[k]).abs() < 1e-6, "output {k}: got {} want {}", got[k], want[k]);
    }
}

#[test]
fn model_file_round_trips_bit_for_bit() {
    let device = cpu_device();
    let logs = small_logs(3, 5);
    let model =
        Surrogate::new(LstmNet::init(&NetConfig { hidden: 8, seed: 3, ..NetConfig::default() }, &device).params(), Scaling::fit(&logs), Default::default());
    let bytes = weights::to_bytes(&model, None, &[("provenance", "{\"test\":1}".into())]);
    let (back, meta) = weights::from_bytes(&bytes, None).unwrap();
    assert_eq!(back.scaling, model.scaling);
    assert_eq!(meta.entries["provenance"], "{\"test\":1}");
    assert_eq!(meta.entries["format"], weights::FORMAT);
    let a = model.predict_logs(&logs);
    let b = back.predict_logs(&logs);
    assert!(a == b, "same predictions after the round trip");
    // Writing the read model again gives the same bytes.
    assert!(weights::to_bytes(&back, None, &[("provenance", "{\"test\":1}".into())]) == bytes, "same bytes");
}

#[test]
fn bad_model_files_name_what_is_wrong() {
    use catheter_core::model_file::ModelFileError;
    let err = |b: &[u8], s: Option<Scaling>| weights::from_bytes(b, s).expect_err("an error");
    let e = err(b"not a model", None);
    assert!(matches!(e, ModelFileError::NotSafetensors(_)) && e.to_string().contains("not a safetensors file"), "{e}");
    let good = hand_file();
    // Without scaling metadata and without --scaling.
    let (m, _) = weights::from_bytes(&good, None).unwrap();
    let stripped = weights::to_bytes(&m, None, &[]);
    assert!(weights::from_bytes(&stripped, None).is_ok(), "to_bytes always writes the scaling");
    // A missing tensor and a wrong shape.
    let t: Vec<(String, Vec<usize>, Vec<u8>)> = vec![("lstm.weight_ih_l0".into(), vec![4, 3], vec![0; 48])];
    let views: Vec<(String, TensorView<'_>)> = t.iter().map(|(n, s, b)| (n.clone(), TensorView::new(Dtype::F32, s.clone(), b).unwrap())).collect();
    let only_one = safetensors::serialize(views, None).unwrap();
    let e = err(&only_one, Some(unit_scaling()));
    assert_eq!(e, ModelFileError::MissingTensor("lstm.weight_hh_l0".into()));
    assert_eq!(e.to_string(), "missing tensor 'lstm.weight_hh_l0'");
    let t2: Vec<(String, Vec<usize>, Vec<u8>)> =
        vec![("lstm.weight_ih_l0".into(), vec![4, 3], vec![0; 48]), ("lstm.weight_hh_l0".into(), vec![4, 2], vec![0; 32])];
    let views: Vec<(String, TensorView<'_>)> = t2.iter().map(|(n, s, b)| (n.clone(), TensorView::new(Dtype::F32, s.clone(), b).unwrap())).collect();
    let bad_shape = safetensors::serialize(views, None).unwrap();
    let e = err(&bad_shape, Some(unit_scaling()));
    assert_eq!(e, ModelFileError::Shape { name: "lstm.weight_hh_l0".into(), found: vec![4, 2], expected: vec![4, 1] });
    assert_eq!(e.to_string(), "tensor 'lstm.weight_hh_l0' has shape [4, 2], expected [4, 1]");
    let no_scaling = {
        let (m, _) = weights::from_bytes(&good, None).unwrap();
        let b = weights::to_bytes(&m, None, &[]);
        // Remove the scaling by re-serialising the tensors alone.
        let st = safetensors::SafeTensors::deserialize(&b).unwrap();
        let views: Vec<(String, TensorView<'_>)> = st.tensors().into_iter().collect();
        safetensors::serialize(views, None).unwrap()
    };
    let e = err(&no_scaling, None);
    assert!(matches!(&e, ModelFileError::MissingMeta { key, .. } if key == "scaling") && e.to_string().contains("no 'scaling'"), "{e}");
    assert!(weights::from_bytes(&no_scaling, Some(unit_scaling())).is_ok());
}

/// `n` short trials of the test protocol on the nominal twin.
fn small_logs(n: usize, seed: u64) -> Vec<TrialLog> {
    use catheter_core::protocol::{generate, ProtocolSet};
    let mut twin = catheter_core::rig::Twin::nominal(seed);
    generate(ProtocolSet::Test, n, seed).iter().map(|s| twin.run_trial(s)).collect()
}

#[test]
fn windows_are_zero_padded_at_the_start_and_masked() {
    let scaled: Vec<[f32; 3]> = (0..12).map(|k| [k as f32, 0.5, 1.0]).collect();
    let mut w = Vec::new();
    push_window(&scaled, 2, &mut w);
    assert_eq!(w.len(), WINDOW * 3);
    assert!(w[..(WINDOW - 3) * 3].iter().all(|&v| v == 0.0));
    assert_eq!(&w[(WINDOW - 3) * 3..], &[0.0, 0.5, 1.0, 1.0, 0.5, 1.0, 2.0, 0.5, 1.0]);
    let mut w = Vec::new();
    push_window(&scaled, 11, &mut w);
    assert_eq!(w[0], 2.0);
    assert_eq!(w[WINDOW * 3 - 3], 11.0);

    let log = TrialLog {
        samples: (0..4).map(|k| Sample { t_s: k as f64 * 0.1, servo1_deg: 0.0, servo2_deg: 180.0, servo3_deg: 0.0, x_mm: k as f64, y_mm: 0.0 }).collect(),
    };
    let ws = WindowSet::build(&[&log], &Scaling::fit(std::slice::from_ref(&log)));
    assert_eq!(ws.len(), 4);
    // The first window has one real step, the last four.
    assert_eq!(ws.mask[..WINDOW].iter().sum::<f32>(), 1.0);
    assert_eq!(ws.mask[3 * WINDOW..].iter().sum::<f32>(), 4.0);
    // The last window's targets end with X scaled 0, 1/3, 2/3, 1.
    let t = &ws.targets[3 * WINDOW * 2..];
    assert_eq!(t[t.len() - 2], 1.0);
}

#[test]
fn scaling_maps_ranges_to_unit_and_back() {
    let logs = small_logs(2, 9);
    let s = Scaling::fit(&logs);
    assert_eq!(s.input(&ServoCommand::new(-175.0, 0.0)), [0.0, 0.0, 0.0]);
    assert_eq!(s.input(&ServoCommand::new(85.0, 88.0)), [1.0, 1.0, 1.0]);
    let x = logs[0].samples[3];
    let p = s.output(x.x_mm, x.y_mm);
    let back = s.output_mm(p[0], p[1]);
    assert!((back[0] - x.x_mm).abs() < 1e-4 && (back[1] - x.y_mm).abs() < 1e-4);
}

/// The paper's windowed forward pass in burn: the last output of each window ending at each
/// step of `s`, scaled.
fn burn_windows(net: &LstmNet, s: &[[f32; 3]], device: &burn::prelude::Device) -> Vec<[f32; 2]> {
    use burn::prelude::*;
    let mut flat = Vec::new();
    for end in 0..s.len() {
        push_window(s, end, &mut flat);
    }
    let rows = s.len();
    let x = Tensor::<3>::from_data(burn::tensor::TensorData::new(flat, [rows, WINDOW, 3]), device);
    let y = net.forward(x).slice([0..rows, WINDOW - 1..WINDOW, 0..2]).into_data().try_to_vec::<f32>().unwrap();
    y.chunks_exact(2).map(|p| [p[0], p[1]]).collect()
}

#[test]
fn the_plain_rust_forward_pass_agrees_with_burn() {
    use catheter_core::surrogate::fast::FastLstm;
    let device = cpu_device();
    let logs = small_logs(2, 21);
    let net = LstmNet::init(&NetConfig { seed: 5, ..NetConfig::default() }, &device);
    let model = Surrogate::new(net.params(), Scaling::fit(&logs), Default::default());
    let fast = FastLstm::new(&net.params());
    let s: Vec<[f32; 3]> = logs[0].samples.iter().map(|x| model.scaling.input_raw([x.servo1_deg, x.servo2_deg, x.servo3_deg])).collect();
    let burn = burn_windows(&net, &s, &device);
    // The surrogate runs the plain-Rust pass, batched.
    let predicted = model.predict_logs(&logs[..1]);
    let mut worst = 0.0f64;
    for (end, b) in burn.iter().enumerate() {
        let mut flat = Vec::new();
        push_window(&s, end, &mut flat);
        let w: [[f32; 3]; WINDOW] = core::array::from_fn(|k| [flat[3 * k], flat[3 * k + 1], flat[3 * k + 2]]);
        let y = fast.window(&w);
        // The window runs layer by layer; ten single steps from a zero state give the same bits.
        let mut state = fast.zero_state();
        let stepped = w.iter().fold([0.0; 2], |_, x| fast.step(*x, &mut state));
        assert_eq!(y.map(f32::to_bits), stepped.map(f32::to_bits), "window ending at {end}");
        let mm = model.scaling.output_mm(y[0], y[1]);
        assert_eq!(predicted[end].map(f64::to_bits), mm.map(f64::to_bits), "the surrogate's batch, window ending at {end}");
        let burn_mm = model.scaling.output_mm(b[0], b[1]);
        worst = worst.max((mm[0] - burn_mm[0]).abs()).max((mm[1] - burn_mm[1]).abs());
    }
    assert!(worst < 1e-3, "largest difference {worst} mm");
}
