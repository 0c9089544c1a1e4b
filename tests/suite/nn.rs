//! Networks: input gradients, dropout, Adam, polyak updates, checkpoints.

use uada::learner::Learner;
use uada::learner::{Agent, Common, Td3Bc, Td3BcParams};
use uada::nn::{Activation, Adam, Checkpoint, MaskRng, Mlp, MlpSpec, Pass};
use uada::replay::Normalizer;

use crate::support::temp_dir;

fn spec(act: Activation, dropout: f32) -> MlpSpec {
    MlpSpec {
        input: 6,
        hidden: vec![32, 32],
        output: 1,
        activation: act,
        tanh_output_scale: None,
        dropout,
        dropout_on_input: false,
        layer_norm: false,
    }
}

fn inputs(n: usize, d: usize, seed: u64) -> Vec<f32> {
    let mut r = MaskRng::new(seed);
    (0..n * d).map(|_| r.normal() as f32).collect()
}

fn finite_difference(net: &Mlp, x: &[f32], n: usize, h: f32) -> Vec<f32> {
    let d = x.len() / n;
    let mut g = vec![0.0; x.len()];
    for k in 0..x.len() {
        let mut xp = x.to_vec();
        let mut xm = x.to_vec();
        xp[k] += h;
        xm[k] -= h;
        let yp = net.forward(&xp, n, Pass::Mean);
        let ym = net.forward(&xm, n, Pass::Mean);
        let i = k / d;
        g[k] = ((yp[i] as f64 - ym[i] as f64) / (2.0 * h as f64)) as f32;
    }
    g
}

fn rel_err(a: &[f32], b: &[f32]) -> f64 {
    let num: f64 = a.iter().zip(b).map(|(x, y)| ((x - y) as f64).powi(2)).sum::<f64>().sqrt();
    let den: f64 = b.iter().map(|y| (*y as f64).powi(2)).sum::<f64>().sqrt();
    num / den
}

#[test]
fn input_gradient_matches_finite_differences() {
    for (act, h) in [(Activation::Tanh, 1e-2f32), (Activation::Relu, 1e-3)] {
        let net = Mlp::new(spec(act, 0.1), 5);
        let n = 8;
        let x = inputs(n, 6, 9);
        let (values, grad) = net.input_gradient(&x, n);
        assert_eq!(values, net.forward(&x, n, Pass::Mean), "values are the mean pass");
        let fd = finite_difference(&net, &x, n, h);
        let e = rel_err(&grad, &fd);
        assert!(e < 1e-3, "{act:?}: relative error {e} ≥ 1e-3");
    }
}

#[test]
fn dropout_masks_keep_one_minus_p_scaled() {
    use uada::nn::mask::PassMask;
    let pm = PassMask::draw(&mut MaskRng::new(1), 0.1);
    let (rows, width) = (331, 303);
    let mut m = vec![0.0f32; rows * width];
    pm.fill(2, width, 0, &mut m);
    let zeros = m.iter().filter(|&&v| v == 0.0).count() as f64 / m.len() as f64;
    assert!((zeros - 0.1).abs() < 0.005, "dropped share {zeros}");
    assert!(m.iter().all(|&v| v == 0.0 || (v - 1.0 / 0.9).abs() < 1e-6));
    // Neighbours are not correlated: the share of pairs dropped together
    // (same row, next column; same column, next row) is about p².
    let both = |d: usize| {
        let pairs = (0..m.len() - d).filter(|&i| (d != 1 || i % width != width - 1) && m[i] == 0.0 && m[i + d] == 0.0).count();
        pairs as f64 / (m.len() - d) as f64
    };
    for d in [1, 16, width] {
        assert!((both(d) - 0.01).abs() < 0.003, "pairs {d} apart dropped together: {}", both(d));
    }
    // Another layer and another pass give other masks.
    let mut other = vec![0.0f32; rows * width];
    pm.fill(3, width, 0, &mut other);
    assert_ne!(m, other);
    PassMask::draw(&mut MaskRng::new(2), 0.1).fill(2, width, 0, &mut other);
    assert_ne!(m, other);
}

/// The vector fill, the in-place application and the definition agree
/// element by element, for widths that end mid-group and rows counted from
/// an offset.
#[test]
fn mask_fill_apply_and_definition_agree() {
    use uada::nn::mask::PassMask;
    let pm = PassMask::draw(&mut MaskRng::new(7), 0.25);
    for width in [1, 16, 17, 31, 32, 33, 48, 300] {
        let (rows, row0) = (9, 5);
        let mut filled = vec![0.0f32; rows * width];
        pm.fill(1, width, row0, &mut filled);
        let k = pm.layer(1);
        for r in 0..rows {
            for c in 0..width {
                let want = if pm.kept(k, width, row0 + r, c) { pm.keep } else { 0.0 };
                assert_eq!(filled[r * width + c], want, "width {width}, row {r}, col {c}");
            }
        }
        let mut full = vec![0.0f32; (row0 + rows) * width];
        pm.fill(1, width, 0, &mut full);
        assert_eq!(&full[row0 * width..], &filled[..], "width {width}: a row offset is the same rows of a taller fill");
        // Every kernel's vector fill (and the scalar one) writes the same mask.
        for kernel in uada::nn::cpu::supported_kernels() {
            let mut other = vec![0.0f32; rows * width];
            pm.fill_with(kernel, 1, width, row0, &mut other);
            assert_eq!(other, filled, "width {width}: the {kernel:?} fill differs");
            // The fused fill-and-multiply gives the bits of a fill followed
            // by a multiply, negative values and their signed zeros included.
            let src: Vec<f32> = (0..rows * width).map(|i| (i as f32 * 0.37).sin() * 3.0).collect();
            let want: Vec<f32> = filled.iter().zip(&src).map(|(m, v)| m * v).collect();
            let mut times = vec![f32::NAN; rows * width];
            pm.fill_times_with(kernel, 1, width, row0, &src, &mut times);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&times), bits(&want), "width {width}: the {kernel:?} fill_times differs");
        }
        let mut ones = vec![1.0f32; (row0 + rows) * width];
        pm.apply(1, width, &mut ones);
        assert_eq!(ones, full, "width {width}: apply multiplies by the same mask");
    }
}

/// The micro-tile height chosen at start-up changes only speed: every
/// height of every kernel this CPU has gives the same bits, with and
/// without the fused epilogue, and the two kernels give the same bits as
/// each other (AVX-512 and AVX2 sum each element's products in the same
/// order with the same fused multiply-adds).
#[cfg(target_arch = "x86_64")]
#[test]
fn every_kernel_and_tile_height_gives_the_same_bits_in_both_a_layouts() {
    use uada::nn::cpu::{supported_kernels, Kernel};
    use uada::nn::sgemm::{max_mr, sgemm_tuned, Epilogue, Gemm, Operand, Tuning};
    let kernels: Vec<Kernel> = supported_kernels().into_iter().filter(|k| *k != Kernel::GemmCrate).collect();
    if kernels.is_empty() {
        eprintln!("skipped: this CPU has neither AVX-512 nor AVX2 + FMA");
        return;
    }
    let (m, k, n) = (53, 300, 70);
    let a = inputs(m, k, 1);
    let w = inputs(n, k, 2);
    let bias = inputs(1, n, 3);
    let pm = uada::nn::mask::PassMask::draw(&mut MaskRng::new(4), 0.1);
    let run = |kernel: Kernel, mr: usize, fused: bool| {
        let mut c = vec![0.0f32; m * n];
        let epi = fused.then(|| Epilogue { bias: bias.as_ptr(), relu: true, mask: Some((pm.layer(1), pm.threshold, pm.keep)), row0: 0 });
        // SAFETY: the kernel is supported; a is m × k and w is n × k row-major (B = wᵀ), c is m × n.
        unsafe {
            let g = Gemm {
                m,
                n,
                k,
                c: c.as_mut_ptr(),
                ldc: n,
                accumulate: false,
                a: Operand { ptr: a.as_ptr(), cs: 1, rs: k as isize },
                b: Operand { ptr: w.as_ptr(), cs: k as isize, rs: 1 },
            };
            sgemm_tuned(Tuning::fixed(kernel, mr), g, 2, epi)
        };
        c
    };
    for fused in [false, true] {
        let want = run(kernels[0], 6, fused);
        for &kernel in &kernels {
            for mr in 1..=max_mr(kernel) {
                assert_eq!(run(kernel, mr, fused), want, "{kernel:?} height {mr}, epilogue {fused}");
            }
        }
    }
    // Aᵀ·B (the weight gradient's layout): for every kernel and height the
    // packed strips (three panels) give the same bits, and the first 20
    // columns equal a one-panel product of the same A, read in place.
    let at = inputs(k, m, 5);
    let bt = inputs(k, n, 6);
    let transposed = |kernel: Kernel, mr: usize, cols: usize| {
        let mut c = vec![0.0f32; m * cols];
        // SAFETY: the kernel is supported; at is k × m and bt k × n row-major, c is m × cols.
        unsafe {
            let g = Gemm {
                m,
                n: cols,
                k,
                c: c.as_mut_ptr(),
                ldc: cols,
                accumulate: false,
                a: Operand { ptr: at.as_ptr(), cs: m as isize, rs: 1 },
                b: Operand { ptr: bt.as_ptr(), cs: 1, rs: n as isize },
            };
            sgemm_tuned(Tuning::fixed(kernel, mr), g, 2, None)
        };
        c
    };
    let want = transposed(kernels[0], 6, n);
    for &kernel in &kernels {
        for mr in 1..=max_mr(kernel) {
            let wide = transposed(kernel, mr, n);
            assert_eq!(wide, want, "{kernel:?} height {mr}, Aᵀ·B");
            let narrow = transposed(kernel, mr, 20);
            for i in 0..m {
                assert_eq!(narrow[i * 20..(i + 1) * 20], wide[i * n..i * n + 20], "{kernel:?} height {mr}, Aᵀ·B row {i}");
            }
        }
    }
    // The fused epilogue is the plain product with bias, ReLU and the mask after it.
    for &kernel in &kernels {
        let plain = run(kernel, 4, false);
        let fused = run(kernel, 4, true);
        let k1 = pm.layer(1);
        for i in 0..m {
            for j in 0..n {
                let v = (plain[i * n + j] + bias[j]).max(0.0);
                let want = if pm.kept(k1, n, i, j) { v * pm.keep } else { 0.0 };
                assert_eq!(fused[i * n + j], want, "{kernel:?} ({i}, {j})");
            }
        }
    }
}

#[test]
fn stochastic_passes_differ_and_p_zero_equals_mean_pass() {
    let x = inputs(4, 6, 2);
    let net = Mlp::new(spec(Activation::Relu, 0.2), 3);
    let mut r = MaskRng::new(4);
    let a = net.forward(&x, 4, Pass::Stochastic(&mut r));
    let b = net.forward(&x, 4, Pass::Stochastic(&mut r));
    assert_ne!(a, b, "fresh masks per pass");
    let det = Mlp::new(spec(Activation::Relu, 0.0), 3);
    assert_eq!(det.forward(&x, 4, Pass::Stochastic(&mut r)), det.forward(&x, 4, Pass::Mean));
}

#[test]
fn first_adam_step_moves_each_parameter_by_lr_against_its_gradient_sign() {
    let mut net = Mlp::new(spec(Activation::Tanh, 0.0), 8);
    let x = inputs(16, 6, 1);
    let y: Vec<f32> = (0..16).map(|i| i as f32 * 0.1).collect();
    let before = net.params();
    let loss = net.forward_graph(net.graph_input(&x, 16, 6), Pass::Mean).weighted_mse(&y, None);
    let grads = loss.backward();
    let g = net.param_grads(&grads);
    let mut opt = Adam::new(1e-3);
    opt.step(&mut net, &grads);
    let after = net.params();
    let mut checked = 0;
    for ((b, a), g) in before.iter().zip(&after).zip(&g) {
        for k in 0..b.len() {
            if g[k].abs() > 1e-4 {
                let expected = -1e-3 * g[k].signum();
                assert!((a[k] - b[k] - expected).abs() < 1e-5, "Δ {} vs {expected}", a[k] - b[k]);
                checked += 1;
            }
        }
    }
    assert!(checked > 100);
}

#[test]
fn adam_fits_a_linear_target() {
    let mut net = Mlp::new(
        MlpSpec {
            input: 2,
            hidden: vec![32],
            output: 1,
            activation: Activation::Relu,
            tanh_output_scale: None,
            dropout: 0.0,
            dropout_on_input: false,
            layer_norm: false,
        },
        1,
    );
    let mut opt = Adam::new(1e-2);
    let x = inputs(128, 2, 3);
    let y: Vec<f32> = (0..128).map(|i| 2.0 * x[2 * i] - x[2 * i + 1] + 0.5).collect();
    let mut last = f32::MAX;
    for _ in 0..600 {
        let loss = net.forward_graph(net.graph_input(&x, 128, 2), Pass::Mean).weighted_mse(&y, None);
        last = loss.values()[0];
        let grads = loss.backward();
        opt.step(&mut net, &grads);
    }
    assert!(last < 0.01, "final MSE {last}");
}

#[test]
fn weighted_mse_weights_rows() {
    let net = Mlp::new(spec(Activation::Relu, 0.0), 2);
    let x = inputs(3, 6, 5);
    let out = net.forward(&x, 3, Pass::Mean);
    let target = vec![0.0f32; 3];
    let w = [2.0f32, 0.0, 1.0];
    let got = net.forward_graph(net.graph_input(&x, 3, 6), Pass::Mean).weighted_mse(&target, Some(&w)).values()[0];
    let expected = (2.0 * out[0] * out[0] + out[2] * out[2]) / 3.0;
    assert!((got - expected).abs() < 1e-5 * expected.abs().max(1.0));
}

#[test]
fn polyak_moves_target_by_tau() {
    let online = Mlp::new(spec(Activation::Relu, 0.0), 1);
    let mut target = Mlp::new(spec(Activation::Relu, 0.0), 2);
    let (o, t0) = (online.params(), target.params());
    target.polyak_from(&online, 0.25);
    let t1 = target.params();
    for k in 0..o[0].len() {
        assert!((t1[0][k] - (0.25 * o[0][k] + 0.75 * t0[0][k])).abs() < 1e-6);
    }
}

#[test]
fn checkpoint_uses_torch_names_and_round_trips() {
    let dir = temp_dir("nn_ckpt");
    let lc: uada::learner::Config = toml::from_str("algo = \"td3bc\"").unwrap();
    let agent = Agent::new(&lc, 3, 1, 2.0, 4);
    let norm = Normalizer { mean: vec![0.1, 0.2, 0.3], std: vec![1.0, 2.0, 3.0] };
    let path = dir.join("c.safetensors");
    agent.save(&path, &lc, &norm, &[("env", "Pendulum-v1".into())]).unwrap();
    let ck = Checkpoint::load(&path).unwrap();
    ck.tensor("actor.layers.0.weight", &[256, 3]).unwrap();
    ck.tensor("critic1.layers.2.weight", &[1, 256]).unwrap();
    ck.tensor("target_critic2.layers.1.bias", &[256]).unwrap();
    assert_eq!(ck.tensor("obs_std", &[3]).unwrap(), vec![1.0, 2.0, 3.0]);
    for key in ["learner", "activation", "dropout", "dropout_on_input", "obs_dim", "act_dim", "hidden", "learner_config"] {
        ck.meta(key).unwrap();
    }
    assert_eq!(ck.meta("hidden").unwrap(), "256,256");
    let (back, norm2, _) = Agent::load(&path).unwrap();
    assert_eq!(norm2, norm);
    let again = dir.join("again.safetensors");
    back.save(&again, &lc, &norm, &[]).unwrap();
    let ck2 = Checkpoint::load(&again).unwrap();
    for name in ck.names() {
        assert_eq!(ck2.tensor_any(name).unwrap(), ck.tensor_any(name).unwrap(), "{name}");
    }
    let err = ck.tensor("actor.layers.0.weight", &[3, 256]).unwrap_err().to_string();
    assert!(err.contains("actor.layers.0.weight") && err.contains("[256, 3]"), "{err}");
}

/// A checkpoint of the first layout (TD3+BC's, without `learner_config`)
/// loads through the migration with the same networks; any other learner
/// without it is refused, naming the learner and the missing key.
#[test]
fn first_layout_checkpoints_are_migrated_or_refused() {
    let dir = temp_dir("nn_ckpt_legacy");
    let lc: uada::learner::Config = toml::from_str("algo = \"td3bc\"\nhidden = [16, 8]\ndropout = 0.2").unwrap();
    let agent = Agent::new(&lc, 3, 1, 2.0, 4);
    let norm = Normalizer { mean: vec![0.1, 0.2, 0.3], std: vec![1.0, 2.0, 3.0] };
    let path = dir.join("new.safetensors");
    agent.save(&path, &lc, &norm, &[]).unwrap();
    let mut ck = Checkpoint::load(&path).unwrap();
    ck.metadata.remove("learner_config");
    let old = dir.join("old.safetensors");
    ck.save(&old).unwrap();
    let (back, norm2, _) = Agent::load(&old).unwrap();
    assert_eq!(norm2, norm);
    let again = dir.join("again.safetensors");
    back.save(&again, &lc, &norm, &[]).unwrap();
    let ck2 = Checkpoint::load(&again).unwrap();
    assert_eq!(ck2.meta("hidden").unwrap(), "16,8");
    assert_eq!(ck2.meta("dropout").unwrap(), "0.2");
    for name in ck.names() {
        assert_eq!(ck2.tensor_any(name).unwrap(), ck.tensor_any(name).unwrap(), "{name}");
    }
    ck.metadata.insert("learner".into(), "cql".into());
    let other = dir.join("other.safetensors");
    ck.save(&other).unwrap();
    let err = Agent::load(&other).unwrap_err().to_string();
    assert!(err.contains("learner_config") && err.contains("`cql`") && err.contains("other.safetensors"), "{err}");
}

/// The fast path and dfdx's ops give the same outputs, masks and gradients.
#[test]
fn fast_path_matches_dfdx_to_float_rounding() {
    use uada::nn::{with_backend, Backend};
    let specs = [
        MlpSpec {
            input: 5,
            hidden: vec![64, 48],
            output: 1,
            activation: Activation::Relu,
            tanh_output_scale: None,
            dropout: 0.1,
            dropout_on_input: false,
            layer_norm: false,
        },
        // A width past one depth block (the epilogue runs on the last
        // block) and widths that end mid-way through a mask group.
        MlpSpec {
            input: 23,
            hidden: vec![300, 40],
            output: 1,
            activation: Activation::Relu,
            tanh_output_scale: None,
            dropout: 0.1,
            dropout_on_input: false,
            layer_norm: false,
        },
        MlpSpec {
            input: 4,
            hidden: vec![32],
            output: 3,
            activation: Activation::Tanh,
            tanh_output_scale: Some(2.0),
            dropout: 0.25,
            dropout_on_input: true,
            layer_norm: false,
        },
        // LayerNorm after each hidden activation (ReBRAC's critics).
        MlpSpec {
            input: 23,
            hidden: vec![64, 48, 40],
            output: 1,
            activation: Activation::Relu,
            tanh_output_scale: None,
            dropout: 0.1,
            dropout_on_input: false,
            layer_norm: true,
        },
        MlpSpec {
            input: 4,
            hidden: vec![32],
            output: 3,
            activation: Activation::Tanh,
            tanh_output_scale: Some(2.0),
            dropout: 0.25,
            dropout_on_input: true,
            layer_norm: true,
        },
    ];
    for spec in specs {
        let net = with_learned_norms(Mlp::new(spec.clone(), 11));
        let n = 37;
        let mut r = MaskRng::new(3);
        let x: Vec<f32> = (0..n * spec.input).map(|_| r.normal() as f32).collect();
        let dy: Vec<f32> = (0..n * spec.output).map(|_| r.normal() as f32).collect();
        for stochastic in [false, true] {
            let run = |b: Backend| {
                with_backend(b, || {
                    fn pass(rng: &mut MaskRng, stochastic: bool) -> Pass<'_> {
                        if stochastic {
                            Pass::Stochastic(rng)
                        } else {
                            Pass::Mean
                        }
                    }
                    let mut rng = MaskRng::new(99);
                    let y = net.forward(&x, n, pass(&mut rng, stochastic));
                    let v = net.vjp(&x, n, pass(&mut rng, stochastic), |_| dy.clone());
                    (y, v)
                })
            };
            let (yf, vf) = run(Backend::Fast);
            let (yd, vd) = run(Backend::Dfdx);
            let close = |a: &[f32], b: &[f32], what: &str| {
                assert_eq!(a.len(), b.len(), "{what}");
                for (i, (p, q)) in a.iter().zip(b).enumerate() {
                    assert!((p - q).abs() <= 1e-4 * (1.0 + q.abs()), "{what}[{i}]: fast {p} vs dfdx {q}");
                }
            };
            close(&yf, &yd, "forward");
            close(&vf.out, &vd.out, "vjp outputs");
            close(&vf.input_grad, &vd.input_grad, "input gradient");
            for (k, (gf, gd)) in vf.param_grads.iter().zip(&vd.param_grads).enumerate() {
                close(gf, gd, &format!("param gradient {k}"));
            }
            if stochastic {
                // dropout really acted: the stochastic pass differs from the mean pass
                assert_ne!(yf, net.forward(&x, n, Pass::Mean));
            }
        }
    }
}

/// `net` with its LayerNorm gains and biases moved off their initial 1 and
/// 0 (so a test sees them act), the rest unchanged.
fn with_learned_norms(mut net: Mlp) -> Mlp {
    let linear = 2 * net.num_layers();
    let mut r = MaskRng::new(17);
    let mut p = net.params();
    for (k, t) in p.iter_mut().enumerate().skip(linear) {
        let base = if k % 2 == 0 { 1.0 } else { 0.0 };
        t.iter_mut().for_each(|v| *v = base + 0.3 * r.normal() as f32);
    }
    net.set_params(&p);
    net
}

#[test]
fn layer_norm_normalises_each_row_and_its_parameters_round_trip() {
    let mut s = spec(Activation::Relu, 0.0);
    s.layer_norm = true;
    s.output = 32;
    s.hidden = vec![32];
    // One hidden layer: the output is W₁ · LN(ReLU(W₀x + b₀)) + b₁, so with
    // W₁ = I and b₁ = 0 the output is the normalised hidden layer itself.
    let mut net = Mlp::new(s.clone(), 3);
    let mut p = net.params();
    assert_eq!(p.len(), 6, "W₀ b₀ W₁ b₁ gain bias");
    assert!(p[4].iter().all(|&g| g == 1.0) && p[5].iter().all(|&b| b == 0.0), "gain starts at 1, bias at 0");
    p[2] = (0..32 * 32).map(|k| if k / 32 == k % 32 { 1.0 } else { 0.0 }).collect();
    p[3] = vec![0.0; 32];
    net.set_params(&p);
    let x = inputs(5, 6, 2);
    let y = net.forward(&x, 5, Pass::Mean);
    for row in y.chunks(32) {
        let mean = row.iter().map(|&v| v as f64).sum::<f64>() / 32.0;
        let var = row.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / 32.0;
        assert!(mean.abs() < 1e-5 && (var - 1.0).abs() < 1e-3, "row mean {mean}, variance {var}");
    }
    let net = with_learned_norms(net);
    let dir = temp_dir("ln-ckpt");
    let path = dir.join("ln.safetensors");
    let mut ck = Checkpoint::new();
    ck.push_net("critic1", &net);
    ck.save(&path).unwrap();
    let ck = Checkpoint::load(&path).unwrap();
    assert_eq!(ck.tensor("critic1.norms.0.weight", &[32]).unwrap(), net.params()[4], "PyTorch's LayerNorm names");
    let mut back = Mlp::new(s, 99);
    back.load_named("critic1", &ck).unwrap();
    assert_eq!(back.forward(&x, 5, Pass::Mean), net.forward(&x, 5, Pass::Mean));
}

/// A TD3+BC update gives the same networks on the fast path and on dfdx's tape.
#[test]
fn td3bc_updates_agree_between_the_fast_path_and_dfdx() {
    use uada::nn::{with_backend, Backend};
    use uada::replay::Batch;
    let n = 64;
    let mut r = MaskRng::new(5);
    let b = Batch {
        n,
        obs_dim: 3,
        act_dim: 1,
        obs: (0..n * 3).map(|_| r.normal() as f32).collect(),
        action: (0..n).map(|_| (r.uniform() as f32 - 0.5) * 3.0).collect(),
        reward: (0..n).map(|_| -(r.uniform() as f32) * 5.0).collect(),
        next_obs: (0..n * 3).map(|_| r.normal() as f32).collect(),
        not_done: (0..n).map(|i| if i % 9 == 0 { 0.0 } else { 1.0 }).collect(),
        next_action: Vec::new(),
        augmented_rows: 0,
        source: None,
    };
    for uwac in [false, true] {
        let params = Td3BcParams {
            common: Common {
                hidden: vec![32, 32],
                uwac: uwac.then(uada::learner::uwac::UwacSpec::default),
                ..Td3BcParams::default().common
            },
            ..Td3BcParams::default()
        };
        let run = |backend: Backend| {
            with_backend(backend, || {
                let mut agent = Td3Bc::new(params.clone(), 3, 1, 2.0, 8);
                let stats: Vec<_> = (0..4).map(|_| agent.update(&b)).collect();
                (agent, stats)
            })
        };
        let (fast, sf) = run(Backend::Fast);
        let (dfdx, sd) = run(Backend::Dfdx);
        for (a, b) in sf.iter().zip(&sd) {
            assert!((a.critic_loss - b.critic_loss).abs() <= 1e-3 * (1.0 + b.critic_loss.abs()), "{a:?} vs {b:?}");
            assert_eq!(a.actor_loss.is_some(), b.actor_loss.is_some());
            if let (Some(x), Some(y)) = (a.actor_loss, b.actor_loss) {
                assert!((x - y).abs() <= 1e-3 * (1.0 + y.abs()), "actor loss {x} vs {y}");
            }
        }
        for (net_f, net_d) in [
            (&fast.actor, &dfdx.actor),
            (&fast.critics.critic1, &dfdx.critics.critic1),
            (&fast.critics.critic2, &dfdx.critics.critic2),
            (&fast.critics.target1, &dfdx.critics.target1),
        ] {
            for (pf, pd) in net_f.params().iter().zip(net_d.params()) {
                for (x, y) in pf.iter().zip(&pd) {
                    assert!((x - y).abs() <= 1e-4, "uwac {uwac}: parameter {x} vs {y}");
                }
            }
        }
    }
}

/// Each of our multiplies this CPU has (AVX-512, AVX2 + FMA) against an
/// f64 reference, over odd shapes (row and column remainders, k beyond one
/// packed block, the narrow path), all three operand layouts, accumulate on
/// and off; and bit-identical results on 1 and 2 threads.
#[cfg(target_arch = "x86_64")]
#[test]
fn our_sgemm_kernels_match_a_reference_and_ignore_the_thread_count() {
    use uada::nn::cpu::{supported_kernels, Kernel};
    use uada::nn::sgemm::{sgemm_tuned, Gemm, Operand, Tuning};
    let kernels: Vec<Kernel> = supported_kernels().into_iter().filter(|k| *k != Kernel::GemmCrate).collect();
    if kernels.is_empty() {
        eprintln!("skipped: this CPU has neither AVX-512 nor AVX2 + FMA");
        return;
    }
    let pool = |t| rayon::ThreadPoolBuilder::new().num_threads(t).build().unwrap();
    let (one, two) = (pool(1), pool(2));
    let shapes =
        [(1, 1, 1), (7, 5, 3), (8, 32, 16), (9, 33, 17), (256, 256, 256), (256, 1, 256), (6, 256, 256), (77, 23, 600), (300, 70, 1100)];
    for (&kernel, &(m, n, k)) in kernels.iter().flat_map(|k| shapes.iter().map(move |s| (k, s))) {
        let a = inputs(m * k, 1, 11);
        let b = inputs(k * n, 1, 12);
        // (label, a's (cs, rs), b's (cs, rs)) for row-major A, Aᵀ stored, Bᵀ stored.
        type Strides = (isize, isize);
        let layouts: [(&str, Strides, Strides); 3] = [
            ("A·B", (1, k as isize), (1, n as isize)),
            ("Aᵀ·B", (m as isize, 1), (1, n as isize)),
            ("A·Bᵀ", (1, k as isize), (k as isize, 1)),
        ];
        for (label, (acs, ars), (bcs, brs)) in layouts {
            for accumulate in [false, true] {
                let c0 = inputs(m * n, 1, 13);
                let mut want = vec![0.0f64; m * n];
                for i in 0..m {
                    for j in 0..n {
                        let mut s = if accumulate { c0[i * n + j] as f64 } else { 0.0 };
                        for p in 0..k {
                            let x = a[(i as isize * ars + p as isize * acs) as usize] as f64;
                            let y = b[(p as isize * brs + j as isize * bcs) as usize] as f64;
                            s += x * y;
                        }
                        want[i * n + j] = s;
                    }
                }
                let run = |pool: &rayon::ThreadPool, threads| {
                    let mut c = c0.clone();
                    pool.install(|| unsafe {
                        let g = Gemm {
                            m,
                            n,
                            k,
                            c: c.as_mut_ptr(),
                            ldc: n,
                            accumulate,
                            a: Operand { ptr: a.as_ptr(), cs: acs, rs: ars },
                            b: Operand { ptr: b.as_ptr(), cs: bcs, rs: brs },
                        };
                        sgemm_tuned(Tuning::fixed(kernel, 5), g, threads, None)
                    });
                    c
                };
                let got1 = run(&one, 1);
                let got2 = run(&two, 2);
                assert_eq!(got1, got2, "{kernel:?} {label} {m}×{n}×{k}: thread count changed the result");
                for (idx, (&g, &w)) in got1.iter().zip(&want).enumerate() {
                    let tol = 1e-5 * (k as f64).sqrt() * (1.0 + w.abs());
                    assert!((g as f64 - w).abs() <= tol, "{kernel:?} {label} {m}×{n}×{k} acc={accumulate} element {idx}: {g} vs {w}");
                }
            }
        }
    }
}

/// TD3+BC on the fast path gives the same bits on 1 and 2 threads: the two
/// critics train at once on split mask generators, and multiplies split
/// rows and panels but never depth.
#[test]
fn td3bc_updates_do_not_depend_on_the_thread_count() {
    use uada::replay::Batch;
    let n = 256;
    let mut r = MaskRng::new(9);
    let b = Batch {
        n,
        obs_dim: 17,
        act_dim: 6,
        obs: (0..n * 17).map(|_| r.normal() as f32).collect(),
        action: (0..n * 6).map(|_| (r.uniform() as f32 - 0.5) * 2.0).collect(),
        reward: (0..n).map(|_| r.normal() as f32).collect(),
        next_obs: (0..n * 17).map(|_| r.normal() as f32).collect(),
        not_done: vec![1.0; n],
        next_action: Vec::new(),
        augmented_rows: 0,
        source: None,
    };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let mut agent = Td3Bc::new(Td3BcParams::default(), 17, 6, 1.0, 3);
            let losses: Vec<f64> = (0..4).map(|_| agent.update(&b).critic_loss).collect();
            (agent.critics.critic1.params(), agent.critics.critic2.params(), agent.actor.params(), losses)
        })
    };
    assert_eq!(run(1), run(2));
}

#[test]
fn the_same_checkpoint_gives_the_same_bytes_whatever_the_metadata_order() {
    // Two maps filled in opposite orders (each with its own hasher keys)
    // iterate differently; the written header must not.
    let build = |reverse: bool| {
        let mut ck = Checkpoint::new();
        ck.push("a.weight", vec![2, 3], (0..6).map(|v| v as f32).collect());
        ck.push("a.bias", vec![2], vec![0.5, -0.5]);
        let mut keys: Vec<usize> = (0..40).collect();
        if reverse {
            keys.reverse();
        }
        for k in keys {
            ck.metadata.insert(format!("key{k}"), format!("value {k}"));
        }
        ck.to_bytes(std::path::Path::new("test.safetensors")).unwrap()
    };
    let (a, b) = (build(false), build(true));
    assert_eq!(a, b, "checkpoint bytes depend on the metadata's insertion order");
    let back = Checkpoint::from_bytes(&a, std::path::Path::new("test.safetensors")).unwrap();
    assert_eq!(back.tensor("a.bias", &[2]).unwrap(), vec![0.5, -0.5]);
    assert_eq!(back.meta("key17").unwrap(), "value 17");
}

/// The generator is xoshiro256++ seeded by SplitMix64 (Vigna's reference
/// algorithms; the values below were computed with them, independently of
/// the crate), and its saved state continues the same stream.
#[test]
fn mask_rng_is_xoshiro256pp_seeded_by_splitmix64() {
    let mut r = MaskRng::new(42);
    assert_eq!(r.state(), [13679457532755275413, 2949826092126892291, 5139283748462763858, 6349198060258255764]);
    let first = [r.next_u64(), r.next_u64()];
    assert_eq!(first, [15021278609987233951, 5881210131331364753]);
    let mut back = MaskRng::from_state(r.state());
    assert_eq!(back.next_u64(), 18149643915985481100);
    assert_eq!(r.next_u64(), 18149643915985481100);
}

/// The first layer computed once for all `T` stacked passes gives the
/// bits of the stacked forward pass, for both ways of stacking, fresh and
/// keyed masks, and on the paths that fall back to stacking (tanh, input
/// dropout).
#[test]
fn forward_repeated_equals_the_stacked_forward_pass() {
    use uada::nn::{repeat_each, Repeat};
    let (n, t) = (37, 9);
    for (act, p, on_input, ln) in [
        (Activation::Relu, 0.1, false, false),
        (Activation::Relu, 0.0, false, false),
        (Activation::Tanh, 0.1, false, false),
        (Activation::Relu, 0.2, true, false),
        (Activation::Relu, 0.1, false, true),
    ] {
        let mut s = spec(act, p);
        s.hidden = vec![64, 48];
        s.input = 23;
        s.dropout_on_input = on_input;
        s.layer_norm = ln;
        let net = with_learned_norms(Mlp::new(s, 5));
        let x = inputs(n, 23, 6);
        for how in [Repeat::Blocks, Repeat::Each] {
            let stacked = match how {
                Repeat::Blocks => (0..t).flat_map(|_| x.iter().copied()).collect::<Vec<f32>>(),
                Repeat::Each => repeat_each(&x, 23, n, t),
            };
            let (mut r1, mut r2) = (MaskRng::new(3), MaskRng::new(3));
            let want = net.forward(&stacked, n * t, Pass::Stochastic(&mut r1));
            let got = net.forward_repeated(&x, n, t, how, Pass::Stochastic(&mut r2));
            assert_eq!(got, want, "{act:?} p {p} input dropout {on_input} LayerNorm {ln} {how:?}: stochastic");
            assert_eq!(r1.next_u64(), r2.next_u64(), "the same draws");
            let keyed = || Pass::Keyed { key: 99, row0: 7 * t };
            assert_eq!(net.forward_repeated(&x, n, t, how, keyed()), net.forward(&stacked, n * t, keyed()), "{act:?} {how:?}: keyed");
        }
    }
}
