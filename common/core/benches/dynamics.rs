//! Criterion benches of the rigid-body algorithms on the 7-DOF slave.
//! Usage: cargo bench -p teleop-core --bench dynamics

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use nalgebra::{DVector, Matrix6, SymmetricEigen};
use rand::{Rng, SeedableRng};
use std::hint::black_box;
use teleop_core::{
    aba::{aba, forward_dynamics_cholesky},
    crba::crba,
    jacobian::tip_jacobian,
    kinematics::forward_kinematics,
    opspace::{operational_space, OpSpaceSettings},
    rnea::rnea,
    ChainSpec, Data, Model,
};

const CONFIGS: usize = 64;

fn setup() -> (Model, Vec<DVector<f64>>, Vec<DVector<f64>>) {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../robots/slave7.urdf");
    let model = Model::from_urdf_file(path, &ChainSpec::default()).unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    let qs = (0..CONFIGS)
        .map(|_| model.random_configuration(&mut rng))
        .collect();
    let vs = (0..CONFIGS)
        .map(|_| DVector::from_fn(model.nv(), |_, _| rng.random_range(-1.0..1.0)))
        .collect();
    (model, qs, vs)
}

fn benches(c: &mut Criterion) {
    let (model, qs, vs) = setup();
    let mut data = Data::new(&model);
    // The bundle of the issue: M, h, J, Λ, J̄, N (σ_min timed separately).
    let settings = OpSpaceSettings {
        sigma_min: false,
        ..OpSpaceSettings::default()
    };
    let with_sigma = OpSpaceSettings::default();
    let mut g = c.benchmark_group("slave7");
    let mut i = 0usize;
    let mut next = || {
        i = (i + 1) % CONFIGS;
        i
    };
    g.bench_function("forward_kinematics", |b| {
        b.iter(|| {
            let k = next();
            forward_kinematics(&model, &mut data, &qs[k]);
            black_box(&data.base_from_tip);
        })
    });
    g.bench_function("tip_jacobian", |b| {
        b.iter(|| {
            let k = next();
            tip_jacobian(&model, &mut data, &qs[k]);
            black_box(&data.jacobian);
        })
    });
    g.bench_function("rnea", |b| {
        b.iter(|| {
            let k = next();
            black_box(rnea(
                &model,
                &mut data,
                &qs[k],
                &vs[k],
                &vs[(k + 1) % CONFIGS],
            ));
        })
    });
    g.bench_function("crba", |b| {
        b.iter(|| {
            let k = next();
            black_box(crba(&model, &mut data, &qs[k]));
        })
    });
    g.bench_function("forward_dynamics_aba", |b| {
        b.iter(|| {
            let k = next();
            black_box(aba(
                &model,
                &mut data,
                &qs[k],
                &vs[k],
                &vs[(k + 1) % CONFIGS],
            ));
        })
    });
    g.bench_function("forward_dynamics_cholesky", |b| {
        b.iter(|| {
            let k = next();
            black_box(forward_dynamics_cholesky(
                &model,
                &mut data,
                &qs[k],
                &vs[k],
                &vs[(k + 1) % CONFIGS],
            ));
        })
    });
    g.bench_function("operational_space", |b| {
        b.iter(|| {
            let k = next();
            operational_space(&model, &mut data, &qs[k], &vs[k], &settings);
            black_box(&data.lambda);
        })
    });
    g.bench_function("operational_space_with_sigma_min", |b| {
        b.iter(|| {
            let k = next();
            operational_space(&model, &mut data, &qs[k], &vs[k], &with_sigma);
            black_box(&data.lambda);
        })
    });
    let m6 = {
        let a = Matrix6::<f64>::from_fn(|r, c| ((r * 7 + c * 3) % 11) as f64 / 11.0);
        a * a.transpose() + Matrix6::identity()
    };
    g.bench_function("symmetric_eigen_6x6", |b| {
        b.iter_batched(
            || m6,
            |m| black_box(SymmetricEigen::new(m)),
            BatchSize::SmallInput,
        )
    });
    g.bench_function("symmetric_eigenvalues_6x6", |b| {
        b.iter(|| black_box(black_box(m6).symmetric_eigenvalues()))
    });
    g.bench_function("cholesky_6x6", |b| {
        b.iter(|| black_box(black_box(m6).cholesky()))
    });
    g.finish();
}

criterion_group! {
    name = group;
    config = Criterion::default()
        .warm_up_time(std::time::Duration::from_millis(500))
        .measurement_time(std::time::Duration::from_secs(2));
    targets = benches
}
criterion_main!(group);
