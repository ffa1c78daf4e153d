//! The plain-Rust back-propagation through time against burn's autodiff: the same loss and
//! the same gradient for every parameter, padded steps and a last-step mask included.
use burn::prelude::*;
use burn::tensor::TensorData;
use catheter_core::rng::Rng;
use catheter_core::surrogate::{NetConfig, WINDOW};
use catheter_train::bptt::{FlatNet, Workspace, SHARDS};
use catheter_train::{cpu_device, LstmNet};

/// A batch of `n` windows with random inputs and targets; window `r` is padded for its first
/// `r % WINDOW` steps (zero inputs, mask 0), as the first windows of a trial are.
fn batch(n: usize, seed: u64) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let mut rng = Rng::new(seed);
    let (mut x, mut y, mut m) = (Vec::new(), Vec::new(), Vec::new());
    for r in 0..n {
        for s in 0..WINDOW {
            let real = s >= r % WINDOW;
            for _ in 0..3 {
                x.push(if real { rng.uniform() as f32 } else { 0.0 });
            }
            for _ in 0..2 {
                y.push(rng.uniform() as f32);
            }
            m.push(if real { 1.0 } else { 0.0 });
        }
    }
    (x, y, m)
}

fn grads_of_burn(net: &LstmNet, x: &[f32], y: &[f32], m: &[f32], device: &Device) -> (f64, Vec<f32>) {
    let n = m.len() / WINDOW;
    let xt = Tensor::<3>::from_data(TensorData::new(x.to_vec(), [n, WINDOW, 3]), device);
    let yt = Tensor::<3>::from_data(TensorData::new(y.to_vec(), [n, WINDOW, 2]), device);
    let mt = Tensor::<3>::from_data(TensorData::new(m.to_vec(), [n, WINDOW, 1]), device);
    let d = (net.forward(xt) - yt) * mt.clone();
    loss_and_grads(net, (d.clone() * d).sum() / (mt.sum() * 2.0))
}

/// The loss's value and its gradient for every parameter, in the flat network's order.
fn loss_and_grads(net: &LstmNet, loss: Tensor<1>) -> (f64, Vec<f32>) {
    let value = loss.clone().into_scalar::<f32>() as f64;
    let grads = loss.backward();
    let v2 = |p: &burn::module::Param<Tensor<2>>| p.val().grad(&grads).unwrap().into_data().convert::<f32>().try_to_vec::<f32>().unwrap();
    let v1 = |p: &burn::module::Param<Tensor<1>>| p.val().grad(&grads).unwrap().into_data().convert::<f32>().try_to_vec::<f32>().unwrap();
    let mut g = Vec::new();
    for l in [&net.l0, &net.l1] {
        g.extend(v2(&l.weight_ih));
        g.extend(v2(&l.weight_hh));
        g.extend(v1(&l.bias_ih));
        g.extend(v1(&l.bias_hh));
    }
    g.extend(v2(&net.fc_weight));
    g.extend(v1(&net.fc_bias));
    (value, g)
}

#[test]
fn gradients_match_burn_autodiff() {
    let device = cpu_device().autodiff();
    // No dropout, so the two passes see the same network.
    let cfg = NetConfig { hidden: 12, dropout: 0.0, seed: 3, ..NetConfig::default() };
    let net = LstmNet::init(&cfg, &device);
    let flat = FlatNet::from_net(&net, 0.0);
    for (n, last_only) in [(13, false), (8, true)] {
        let (x, y, mut m) = batch(n, 7 + n as u64);
        if last_only {
            m.iter_mut().enumerate().for_each(|(k, w)| *w = if k % WINDOW == WINDOW - 1 { 1.0 } else { 0.0 });
        }
        let (loss_burn, g_burn) = grads_of_burn(&net, &x, &y, &m, &device);
        let mut shards: Box<[Workspace; SHARDS]> = Box::default();
        let loss = flat.loss_grad(&x, &y, &m, None, &mut shards);
        let g = &shards[0].grad;
        assert!((loss - loss_burn).abs() <= 1e-5 * loss_burn.abs(), "loss {loss} vs burn {loss_burn}");
        assert_eq!(g.len(), g_burn.len());
        let scale = g_burn.iter().fold(0.0f32, |a, v| a.max(v.abs()));
        assert!(scale > 1e-3, "a gradient to compare");
        for (k, (a, b)) in g.iter().zip(&g_burn).enumerate() {
            assert!((a - b).abs() <= 1e-4 * scale, "parameter {k}: {a} vs burn {b} (n {n}, last only {last_only})");
        }
    }
}

#[test]
fn the_flat_network_round_trips_through_burn_and_dropout_repeats_from_its_seed() {
    let device = cpu_device();
    let cfg = NetConfig { hidden: 8, seed: 5, ..NetConfig::default() };
    let net = LstmNet::init(&cfg, &device);
    let flat = FlatNet::from_net(&net, cfg.dropout);
    assert_eq!(FlatNet::from_net(&flat.to_net(LstmNet::init(&cfg, &device)), cfg.dropout), flat);

    let (x, y, m) = batch(9, 1);
    let mut shards: Box<[Workspace; SHARDS]> = Box::default();
    let plain = flat.loss_grad(&x, &y, &m, None, &mut shards);
    let a = flat.loss_grad(&x, &y, &m, Some(42), &mut shards);
    let ga = shards[0].grad.clone();
    let b = flat.loss_grad(&x, &y, &m, Some(42), &mut shards);
    assert_eq!((a, &ga), (b, &shards[0].grad), "same dropout seed, same loss and gradient");
    assert_ne!(a, plain, "dropout changes the pass");
    assert_ne!(a, flat.loss_grad(&x, &y, &m, Some(43), &mut shards), "another seed, other masks");
}

/// burn's autodiff over `t`-step sequences from the initial state `init` (the state itself
/// held constant: truncated back-propagation).
fn grads_of_burn_seq(net: &LstmNet, x: &[f32], y: &[f32], m: &[f32], t: usize, init: &catheter_train::bptt::SeqState, device: &Device) -> (f64, Vec<f32>) {
    let n = m.len() / t;
    let hd = net.hidden();
    let xt = Tensor::<3>::from_data(TensorData::new(x.to_vec(), [n, t, 3]), device);
    let yt = Tensor::<3>::from_data(TensorData::new(y.to_vec(), [n, t, 2]), device);
    let mt = Tensor::<3>::from_data(TensorData::new(m.to_vec(), [n, t, 1]), device);
    let st = |v: &[f32]| Tensor::<2>::from_data(TensorData::new(v.to_vec(), [n, hd]), device);
    let (h0, _) = net.l0.forward(xt, Some((st(&init[0].h), st(&init[0].c))));
    let (h1, _) = net.l1.forward(h0, Some((st(&init[1].h), st(&init[1].c))));
    let w = net.fc_weight.val().transpose().unsqueeze::<3>();
    let p = h1.matmul(w) + net.fc_bias.val().unsqueeze::<3>();
    let d = (p - yt) * mt.clone();
    loss_and_grads(net, (d.clone() * d).sum() / (mt.sum() * 2.0))
}

#[test]
fn chunks_of_trials_from_a_carried_state_match_burn_autodiff_and_chain() {
    use catheter_train::bptt::{LayerState, SeqState};
    let device = cpu_device().autodiff();
    let cfg = NetConfig { hidden: 12, dropout: 0.0, seed: 5, ..NetConfig::default() };
    let net = LstmNet::init(&cfg, &device);
    let flat = FlatNet::from_net(&net, 0.0);
    let (n, t, hd) = (5, 23, 12);
    let mut rng = Rng::new(17);
    let mut v = |k: usize, a: f64| (0..k).map(|_| (a * (2.0 * rng.uniform() - 1.0)) as f32).collect::<Vec<f32>>();
    let (x, y) = (v(n * 2 * t * 3, 1.0), v(n * 2 * t * 2, 1.0));
    // The second sequence of each pair ends early (padding, mask 0).
    let m: Vec<f32> = (0..n * 2 * t).map(|k| if (k / (2 * t)) % 2 == 1 && k % (2 * t) >= 2 * t - 7 { 0.0 } else { 1.0 }).collect();
    let init: SeqState = [LayerState { h: v(n * hd, 0.5), c: v(n * hd, 0.8) }, LayerState { h: v(n * hd, 0.5), c: v(n * hd, 0.8) }];
    // One chunk of t steps from `init`, against burn.
    let split = |a: &[f32], w: usize, part: usize| -> Vec<f32> { a.chunks(2 * t * w).flat_map(|r| r[part * t * w..(part + 1) * t * w].to_vec()).collect() };
    let (x1, y1, m1) = (split(&x, 3, 0), split(&y, 2, 0), split(&m, 1, 0));
    let (loss_burn, g_burn) = grads_of_burn_seq(&net, &x1, &y1, &m1, t, &init, &device);
    let mut shards: Box<[Workspace; SHARDS]> = Box::default();
    let (loss, mid) = flat.loss_grad_seq(&x1, &y1, &m1, t, Some(&init), None, &mut shards);
    assert!((loss - loss_burn).abs() <= 1e-5 * loss_burn.abs(), "loss {loss} vs burn {loss_burn}");
    let scale = g_burn.iter().fold(0.0f32, |a, v| a.max(v.abs()));
    for (k, (a, b)) in shards[0].grad.iter().zip(&g_burn).enumerate() {
        assert!((a - b).abs() <= 1e-4 * scale, "parameter {k}: {a} vs burn {b}");
    }
    // Two chunks in turn, the second from where the first ended, give the outputs of one pass
    // over both (the state carries exactly).
    let (x2, y2, m2) = (split(&x, 3, 1), split(&y, 2, 1), split(&m, 1, 1));
    flat.loss_grad_seq(&x2, &y2, &m2, t, Some(&mid), None, &mut shards);
    let chunked: Vec<f32> = {
        let mut ws = Workspace::default();
        flat.forward_seq(&x2, n, t, Some(&mid), None, &mut ws).to_vec()
    };
    let mut ws = Workspace::default();
    let whole = flat.forward_seq(&x, n, 2 * t, Some(&init), None, &mut ws).to_vec();
    let outputs = 2;
    for s in 0..t {
        for r in 0..n {
            for k in 0..outputs {
                let a = chunked[(s * n + r) * outputs + k];
                let b = whole[((t + s) * n + r) * outputs + k];
                assert!((a - b).abs() <= 1e-6, "step {s} of the second chunk, sequence {r}: {a} vs {b}");
            }
        }
    }
}
