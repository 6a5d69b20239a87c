//! The PCL forest on a rendered standing body at 2.5 m (640×480), stride 1 and 2.
//! Skips with a message when the shared forest is not found (see `locate_shared_forest`).

use criterion::{criterion_group, criterion_main, Criterion};
use depth_tracker::forest::{keep_every, locate_shared_forest, Forest, TreeCache};
use depth_tracker::image::{self, DepthImage, BACKGROUND_MM};
use kinect_v1::render::{self, Pose, RenderOptions, SceneChoice};

fn body_frame() -> (Vec<u16>, Vec<u32>) {
    let raw = render::render_raw(
        &Pose::standing(2.5, 0.8),
        &RenderOptions {
            scene: SceneChoice::BodyOnly,
            ..Default::default()
        },
        0,
    );
    let img = DepthImage::from_raw(&raw, &image::raw_to_mm_table());
    let pixels = (0..img.mm.len() as u32)
        .filter(|&i| img.mm[i as usize] != 0)
        .collect();
    let mm = img
        .mm
        .iter()
        .map(|&d| if d == 0 { BACKGROUND_MM } else { d })
        .collect();
    (mm, pixels)
}

fn bench(c: &mut Criterion) {
    let Some(dir) = locate_shared_forest() else {
        eprintln!("forest bench skipped: PCL forest not found (set SESC_FOREST_DIR)");
        return;
    };
    let t0 = std::time::Instant::now();
    let forest = Forest::load_dir(&dir).expect("loading the forest");
    eprintln!(
        "loaded {} trees from {} in {:.2} s",
        forest.trees().len(),
        dir.display(),
        t0.elapsed().as_secs_f64()
    );
    // Start-up through the binary cache (docs/performance.md): the first load writes it.
    let cache_dir = tempfile::tempdir().expect("a temporary cache directory");
    let cache = TreeCache::new(cache_dir.path());
    Forest::load_dir_cached(&dir, &cache).expect("filling the cache");
    let mut group = c.benchmark_group("forest_load");
    group.sample_size(10);
    group.bench_function("from_cache", |b| {
        b.iter(|| {
            Forest::load_dir_cached(&dir, &cache)
                .expect("cached load")
                .trees()
                .len()
        })
    });
    group.finish();
    let (mm, pixels) = body_frame();
    eprintln!("{} person pixels", pixels.len());
    let mut out = Vec::new();
    c.bench_function("forest_3_trees_stride1", |b| {
        b.iter(|| {
            forest.label_pixels(&mm, 640, 480, &pixels, &mut out);
            out.len()
        })
    });
    let mut kept = Vec::new();
    c.bench_function("forest_3_trees_stride2", |b| {
        b.iter(|| {
            keep_every(&pixels, 640, 2, &mut kept);
            forest.label_pixels_strided(&mm, 640, 480, &kept, 2, &mut out);
            out.len()
        })
    });
    eprintln!("stride 2 labels {} pixels", kept.len());
    let tree = &forest.trees()[0];
    let mut one = Vec::new();
    c.bench_function("forest_1_tree_stride1", |b| {
        b.iter(|| {
            tree.label_pixels(&mm, 640, 480, &pixels, forest.rounding, &mut one);
            one.len()
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench
}
criterion_main!(benches);
