//! Synthetic data for the policy's tests only: 32×32 frames of a red object square and a blue
//! goal square on a noisy grey table, with targets that are functions of what the frame shows:
//! waypoints (K = 8 points from the object to the goal, normalized image coordinates), action
//! chunks (L = 24 steps whose xy move toward the goal and whose gripper value depends on the
//! instruction's verb), the object pixel, and IDM episodes in which the object moves by the
//! recorded action. Everything is drawn from explicit seeds.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::idm::IdmEpisode;
use super::sample::{PolicyDataset, TrainingSample};
use crate::image::RgbImage;

pub const SIZE: u32 = 32;
pub const INSTRUCTIONS: [&str; 2] = [
    "pick the cube and place it on the pad",
    "push the cube to the pad",
];

fn draw_square(image: &mut RgbImage, centre: [f32; 2], half: i32, rgb: [u8; 3]) {
    let cx = (centre[0] * SIZE as f32) as i32;
    let cy = (centre[1] * SIZE as f32) as i32;
    for y in cy - half..=cy + half {
        for x in cx - half..=cx + half {
            if (0..SIZE as i32).contains(&x) && (0..SIZE as i32).contains(&y) {
                image.set(x as u32, y as u32, rgb);
            }
        }
    }
}

/// A frame with the object at `object` and the goal at `goal` (normalized coordinates).
pub fn render(object: [f32; 2], goal: [f32; 2], rng: &mut ChaCha8Rng) -> RgbImage {
    let mut image = RgbImage::filled(SIZE, SIZE, [0, 0, 0]);
    for y in 0..SIZE {
        for x in 0..SIZE {
            let v = 100u8.saturating_add(rng.random_range(0..20));
            image.set(x, y, [v, v, v]);
        }
    }
    draw_square(&mut image, goal, 3, [40, 60, 220]);
    draw_square(&mut image, object, 2, [230, 40, 30]);
    image
}

/// One labelled sample: waypoints, chunk and pixel of a random scene.
pub fn sample(rng: &mut ChaCha8Rng) -> TrainingSample {
    let object = [rng.random_range(0.15..0.85), rng.random_range(0.15..0.85)];
    let goal = [rng.random_range(0.15..0.85), rng.random_range(0.15..0.85)];
    let verb = rng.random_range(0..2);
    let image = render(object, goal, rng);
    let mut waypoints = Vec::with_capacity(16);
    for k in 1..=8 {
        let t = k as f32 / 8.0;
        waypoints.push(object[0] + t * (goal[0] - object[0]));
        waypoints.push(object[1] + t * (goal[1] - object[1]));
    }
    let gripper = if verb == 0 { 1.0 } else { -1.0 };
    let mut chunk = Vec::with_capacity(24 * 7);
    for l in 0..24 {
        let fade = 1.0 - l as f32 / 24.0;
        chunk.push(((goal[0] - object[0]) * 1.5 * fade).clamp(-1.0, 1.0));
        chunk.push(((goal[1] - object[1]) * 1.5 * fade).clamp(-1.0, 1.0));
        chunk.extend_from_slice(&[0.0, 0.0, 0.0, 0.0, gripper]);
    }
    TrainingSample {
        image,
        instruction: INSTRUCTIONS[verb].to_string(),
        action_chunk: Some(chunk),
        aux_target: Some(waypoints),
        ee_normalized: Some(object),
        // About half the samples carry a robot state (TCP over the object, gripper open), the
        // others none, like real and generated frames; independent of the instruction.
        proprio: (goal[0] > 0.5).then(|| vec![object[0], object[1], 0.3, 1.0]),
    }
}

/// `count` samples from `seed`.
pub fn dataset(count: usize, seed: u64) -> PolicyDataset {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    PolicyDataset::new((0..count).map(|_| sample(&mut rng)).collect())
}

/// Episodes in which the object moves each step by a random action (normalized: one unit =
/// 0.1 of the image), the goal fixed.
pub fn idm_episodes(count: usize, length: usize, seed: u64) -> Vec<IdmEpisode> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..count as u32)
        .map(|episode| {
            let goal = [rng.random_range(0.2..0.8), rng.random_range(0.2..0.8)];
            let mut object = [rng.random_range(0.3..0.7), rng.random_range(0.3..0.7)];
            let mut frames = vec![render(object, goal, &mut rng)];
            let mut actions = Vec::new();
            for _ in 1..length {
                let a: [f32; 2] = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
                let next = [
                    (object[0] + 0.1 * a[0]).clamp(0.1, 0.9),
                    (object[1] + 0.1 * a[1]).clamp(0.1, 0.9),
                ];
                let taken = [(next[0] - object[0]) * 10.0, (next[1] - object[1]) * 10.0];
                actions.push([taken[0], taken[1], 0.0, 0.0, 0.0, 0.0, 0.0]);
                object = next;
                frames.push(render(object, goal, &mut rng));
            }
            IdmEpisode {
                episode,
                frames,
                actions,
            }
        })
        .collect()
}
