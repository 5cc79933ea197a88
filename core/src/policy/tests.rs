use ndarray::Array2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;

fn small_net(seed: u64) -> Mlp {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let offset: Vec<f32> = (0..4).map(|_| rng.random_range(-0.5..0.5)).collect();
    let scale: Vec<f32> = (0..4).map(|_| rng.random_range(0.5..2.0)).collect();
    let mut net = Mlp::new_random(&[4, 7, 6, 3], &offset, &scale, &mut rng).unwrap();
    net.update_layers(|layers| {
        for layer in layers {
            layer.bias.mapv_inplace(|_| rng.random_range(-0.3..0.3));
        }
    });
    net
}

fn random_batch(rows: usize, cols: usize, seed: u64) -> Array2<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Array2::from_shape_fn((rows, cols), |_| rng.random_range(-1.5..1.5))
}

#[test]
fn batched_forward_equals_single_forward() {
    let net = small_net(1);
    let x = random_batch(crate::policy::lanes::CHUNK + 50, 4, 2);
    let batched = net.forward_batch(x.view());
    for (row, out) in x.rows().into_iter().zip(batched.rows()) {
        let single = net.forward(row.as_slice().unwrap());
        for (a, b) in single.iter().zip(out.iter()) {
            assert!((a - b).abs() <= 1e-5 * (1.0 + a.abs()), "{a} vs {b}");
        }
    }
}

#[test]
fn batched_forward_of_the_pong_network_equals_single_forward_bit_for_bit() {
    // 5-32-32-3, 2 chunks of games as lanes and 37 rows left over for the row kernel (not a
    // multiple of its block either).
    let config = crate::pong::PongConfig::default();
    let policy =
        crate::policy::Policy::new_random(&config, &crate::policy::DEFAULT_HIDDEN, 5).unwrap();
    let x = random_batch(2 * crate::policy::lanes::CHUNK + 37, 5, 6);
    let batched = policy.net.forward_batch(x.view());
    for (row, out) in x.rows().into_iter().zip(batched.rows()) {
        let single = policy.net.forward(row.as_slice().unwrap());
        // Bit for bit: an actor that batches acts exactly like one that does not.
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&single), bits(out.as_slice().unwrap()));
    }
}

#[test]
fn batched_greedy_actions_equal_single_ones() {
    let config = crate::pong::PongConfig::default();
    let policy =
        crate::policy::Policy::new_random(&config, &crate::policy::DEFAULT_HIDDEN, 9).unwrap();
    let observations: Vec<[f32; 5]> = (0..(crate::policy::lanes::CHUNK + 45) as u64)
        .map(|seed| crate::pong::serve(&config, seed).observation())
        .collect();
    let (mut scratch, mut logits, mut actions) = Default::default();
    policy.act_rows(&observations, &mut scratch, &mut logits, &mut actions);
    let mut single = ForwardScratch::default();
    let expected: Vec<_> = observations.iter().map(|o| policy.act(o, &mut single)).collect();
    assert_eq!(actions, expected);
}

#[test]
fn gradient_matches_finite_differences() {
    let net = small_net(3);
    let x = random_batch(16, 4, 4);
    let actions: Vec<usize> = (0..16).map(|i| i % 3).collect();
    // Signed weights, as REINFORCE uses them.
    let weights: Vec<f32> = (0..16).map(|i| if i % 4 == 0 { -0.7 } else { 1.3 }).collect();
    let bonus = 0.3;
    let (_, grads) = net.policy_loss(x.view(), &actions, &weights, bonus);
    let eps = 1e-2f32;
    let (mut dot, mut analytic_sq, mut numeric_sq) = (0.0f64, 0.0f64, 0.0f64);
    let mut checked = 0;
    for l in 0..net.layers().len() {
        let (rows, cols) = net.layers()[l].weights.dim();
        let params: Vec<(usize, Option<usize>)> = (0..rows)
            .flat_map(|r| (0..cols).map(move |c| (r, Some(c))))
            .chain((0..rows).map(|r| (r, None)))
            .collect();
        for (r, c) in params {
            let loss_at = |delta: f32| {
                let mut probe = net.clone();
                probe.update_layers(|layers| match c {
                    Some(c) => layers[l].weights[(r, c)] += delta,
                    None => layers[l].bias[r] += delta,
                });
                probe.policy_loss(x.view(), &actions, &weights, bonus).0
            };
            let numeric = (loss_at(eps) - loss_at(-eps)) / (2.0 * f64::from(eps));
            let analytic = f64::from(match c {
                Some(c) => grads.layers[l].0[(r, c)],
                None => grads.layers[l].1[r],
            });
            dot += numeric * analytic;
            analytic_sq += analytic * analytic;
            numeric_sq += numeric * numeric;
            checked += 1;
        }
    }
    let cosine = dot / (analytic_sq.sqrt() * numeric_sq.sqrt());
    let norm_ratio = analytic_sq.sqrt() / numeric_sq.sqrt();
    assert!(checked == net.parameter_count());
    assert!(cosine > 0.999, "cosine similarity {cosine}");
    assert!((norm_ratio - 1.0).abs() < 0.01, "norm ratio {norm_ratio}");
}

#[test]
fn adam_reduces_supervised_loss() {
    let mut net = small_net(5);
    let x = random_batch(64, 4, 6);
    // A learnable target: the sign pattern of two inputs.
    let actions: Vec<usize> =
        x.rows().into_iter().map(|r| usize::from(r[0] > 0.0) + usize::from(r[1] > 0.0)).collect();
    let weights = vec![1.0; 64];
    let mut adam = Adam::new(&net, 1e-2);
    let before = net.weighted_cross_entropy(x.view(), &actions, &weights).0;
    for _ in 0..300 {
        let (_, g) = net.weighted_cross_entropy(x.view(), &actions, &weights);
        adam.step(&mut net, &g);
    }
    let after = net.weighted_cross_entropy(x.view(), &actions, &weights).0;
    assert!(after < before * 0.3, "loss {before} -> {after}");
    assert_eq!(adam.steps(), 300);
}

#[test]
fn argmax_breaks_ties_to_the_lowest_index() {
    assert_eq!(argmax(&[1.0, 1.0, 0.0]), 0);
    assert_eq!(argmax(&[0.0, 2.0, 2.0]), 1);
    assert_eq!(argmax(&[0.0, 1.0, 2.0]), 2);
}

fn pong_policy() -> Policy {
    let mut p =
        Policy::new_random(&crate::pong::PongConfig::default(), &DEFAULT_HIDDEN, 9).unwrap();
    p.version = 42;
    p.info.insert("trained_by".into(), "test".into());
    p
}

#[test]
fn file_round_trip_is_bit_exact() {
    let policy = pong_policy();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("p.fmrlpol");
    policy.save(&path).unwrap();
    let back = Policy::load(&path).unwrap();
    assert_eq!(back, policy);
    assert_eq!(back.to_bytes(), policy.to_bytes());
}

#[test]
fn damaged_files_are_refused_with_a_reason() {
    let bytes = pong_policy().to_bytes();
    let err = |b: &[u8]| Policy::from_bytes(b).unwrap_err().to_string();
    assert!(err(b"").contains("magic"));
    assert!(err(b"hello world, not a policy").contains("magic"));
    assert!(err(&bytes[..bytes.len() - 9]).contains("checksum"));
    let mut flipped = bytes.clone();
    flipped[100] ^= 0x40;
    assert!(err(&flipped).contains("checksum"));
    let mut future = bytes.clone();
    future[8] = 9;
    assert!(err(&future).contains("version 9 is not supported"));
}

/// Rebuilds a file with a valid checksum around a chosen header and parameters, to reach the
/// checks behind the checksum.
fn forge(header: &str, params: &[f32]) -> Vec<u8> {
    let mut out = MAGIC.to_vec();
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&(header.len() as u32).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for p in params {
        out.extend_from_slice(&p.to_le_bytes());
    }
    let crc = crc32fast::hash(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

#[test]
fn wrong_shapes_and_non_finite_weights_are_refused() {
    // 5-2-3: 2*5 normalisation + 5*2+2 + 2*3+3 = 31 parameters.
    let header = r#"{"layer_sizes":[5,2,3],"version":1}"#;
    let mut params = vec![0.5f32; 31];
    assert!(Policy::from_bytes(&forge(header, &params)).is_ok());
    let short = Policy::from_bytes(&forge(header, &params[..30])).unwrap_err().to_string();
    assert!(short.contains("need 31 parameters"), "{short}");
    params[20] = f32::NAN;
    assert!(Policy::from_bytes(&forge(header, &params))
        .unwrap_err()
        .to_string()
        .contains("non-finite"));
    params[20] = f32::INFINITY;
    assert!(Policy::from_bytes(&forge(header, &params))
        .unwrap_err()
        .to_string()
        .contains("non-finite"));
    // A valid network that is not a Pong policy (4 inputs).
    let not_pong =
        Policy::from_bytes(&forge(r#"{"layer_sizes":[4,2,3],"version":1}"#, &[0.5; 8 + 10 + 9]));
    assert!(not_pong.unwrap_err().to_string().contains("maps 5 inputs"));
    let huge = Policy::from_bytes(&forge(r#"{"layer_sizes":[5,100000,3],"version":1}"#, &[]));
    assert!(huge.unwrap_err().to_string().contains("unusable layer sizes"));
    let junk = Policy::from_bytes(&forge("{not json", &[]));
    assert!(junk.unwrap_err().to_string().contains("not valid JSON"));
}

#[test]
fn input_gradient_matches_finite_differences() {
    let net = small_net(8);
    let c = [1.0f32, -1.0, 0.5];
    let x = [0.3f32, -0.2, 0.9, 0.1];
    let (logits, grad) = net.input_gradient(&x, &c);
    assert_eq!(logits, net.forward(&x));
    let objective =
        |x: &[f32]| -> f64 { net.forward(x).iter().zip(&c).map(|(z, c)| f64::from(z * c)).sum() };
    for d in 0..4 {
        let eps = 1e-3f32;
        let (mut up, mut down) = (x, x);
        up[d] += eps;
        down[d] -= eps;
        let numeric = (objective(&up) - objective(&down)) / (2.0 * f64::from(eps));
        assert!(
            (numeric - f64::from(grad[d])).abs() < 1e-2 * (1.0 + numeric.abs()),
            "dim {d}: {numeric} vs {}",
            grad[d]
        );
    }
}
