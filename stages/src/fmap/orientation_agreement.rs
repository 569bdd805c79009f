//! A ground-truth-free check of a point map's orientation: does it carry the source's
//! triangles onto the target with their winding kept, or mirrored?
//!
//! For a source face (a, b, c), its image `(T(a), T(b), T(c))` is a (small, for a continuous
//! map) triangle on the target. Its normal `(q_b − q_a) × (q_c − q_a)` agrees with the target
//! surface's normal there (the sum of the three vertex normals) when T preserves orientation
//! locally, and is opposite where T is a mirror image. Intrinsic quantities (descriptors,
//! geodesic distortion) cannot see a symmetric flip of a symmetric shape; this can.
//!
//! The agreement is the area-weighted mean of the signs over faces whose image has three
//! distinct vertices, in [−1, 1]: near 1 for an orientation-preserving map, near −1 for its
//! mirror image, in between for partial flips (a flipped arm or leg) and near 0 for noise.

use crate::mesh::{add, cross, dot, sub, Mesh};

/// Area-weighted mean orientation sign of `map`'s face images (see the module docs); `None`
/// when no face has a non-degenerate image. `map` must be a valid map from `source` into
/// `target` (one target vertex per source vertex, each in range).
pub fn orientation_agreement(source: &Mesh, target: &Mesh, map: &[u32]) -> Option<f64> {
    assert_eq!(
        map.len(),
        source.n_vertices(),
        "one image per source vertex"
    );
    let normals = target.vertex_normals();
    let q = target.vertices();
    let (mut signed, mut total) = (0.0, 0.0);
    for (face, area) in source.faces().iter().zip(source.face_areas()) {
        let [a, b, c] = face.map(|v| map[v as usize] as usize);
        if a == b || b == c || a == c || area <= 0.0 {
            continue;
        }
        let image = cross(sub(q[b], q[a]), sub(q[c], q[a]));
        let reference = add(add(normals[a], normals[b]), normals[c]);
        let s = dot(image, reference);
        if s != 0.0 {
            signed += area * s.signum();
            total += area;
        }
    }
    (total > 0.0).then(|| signed / total)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::primitives::icosphere;
    use crate::synth::SplitMix64;

    fn shape() -> Mesh {
        icosphere(3)
            .map_vertices(|[x, y, z]| [x * 0.8, y * 1.2, z + 0.2 * x * y])
            .unwrap()
    }

    #[test]
    fn identity_agrees_and_mirror_disagrees() {
        let s = shape();
        let n = s.n_vertices();
        let identity: Vec<u32> = (0..n as u32).collect();
        assert_eq!(orientation_agreement(&s, &s, &identity), Some(1.0));
        // The mirror x → −x of this shape is a symmetry (icosphere vertices are symmetric):
        // the map to the mirrored vertex reverses every triangle.
        let v = s.vertices();
        let mirror: Vec<u32> = v
            .iter()
            .map(|&[x, y, z]| {
                (0..n)
                    .min_by(|&i, &j| {
                        let d = |t: usize| crate::mesh::norm(sub(v[t], [-x, y, z]));
                        d(i).total_cmp(&d(j))
                    })
                    .unwrap() as u32
            })
            .collect();
        assert_eq!(orientation_agreement(&s, &s, &mirror), Some(-1.0));
        // Vertex order does not matter: the same maps on a shuffled target agree the same.
        let order = SplitMix64::new(3).permutation(n);
        let shuffled = s.permuted(&order);
        let moved: Vec<u32> = identity.iter().map(|&t| order[t as usize]).collect();
        assert_eq!(orientation_agreement(&s, &shuffled, &moved), Some(1.0));
    }

    #[test]
    fn random_maps_are_near_zero_and_constant_maps_undefined() {
        let s = shape();
        let n = s.n_vertices();
        let mut rng = SplitMix64::new(1);
        let random: Vec<u32> = (0..n).map(|_| (rng.next_u64() % n as u64) as u32).collect();
        let a = orientation_agreement(&s, &s, &random).unwrap();
        assert!(a.abs() < 0.2, "{a}");
        assert_eq!(orientation_agreement(&s, &s, &vec![0; n]), None);
    }
}
