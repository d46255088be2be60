//! Tests across stages: each path of the pipeline against another one, through the public
//! entry points (kept here, above every module, so no module's tests reach up the graph).

mod candidates {

    use crate::blocked::match_source;
    use crate::candidates::{check_lengths, run_job};
    use crate::differences::TemplateDifferences;
    use crate::enhance::EnhanceMode;
    use crate::job::Job;
    use crate::params::tests_support::paper_settings;
    use crate::params::{Params, Settings};

    use crate::search::{Matches, Window};

    use crate::simd::SimdLevel;
    use crate::templates::TemplatesRef;
    use crate::testutil::noise;

    fn params(window: Window, ds_min: usize, candidates: Option<usize>) -> Params {
        let s = Settings {
            window,
            ds: 6,
            ds_min,
            vmax: 1.25,
            r_exclude: 6,
            candidates,
            ..paper_settings()
        };
        s.compile().unwrap()
    }

    fn run(src: &TemplateDifferences<'_>, p: &Params, level: SimdLevel, threads: usize) -> Matches {
        match_source(
            src,
            p,
            usize::MAX,
            false,
            level,
            threads,
            &mut |_, _| Ok(()),
        )
        .unwrap()
        .matches
    }

    fn bits(m: &Matches) -> Vec<(i64, u32, u32, u32, bool)> {
        (0..m.score.len())
            .map(|i| {
                (
                    m.reference_index[i],
                    m.score[i].to_bits(),
                    m.ratio[i].to_bits(),
                    m.velocity[i].to_bits(),
                    m.matched[i],
                )
            })
            .collect()
    }

    #[test]
    fn as_many_candidates_as_references_is_the_exhaustive_search() {
        // References from below to above a search step (16 or 32 anchors), odd sizes,
        // every level and window, whole and shortened sequences.
        let d = 40;
        for (n, m) in [(23usize, 30usize), (97, 41), (301, 37)] {
            let (r, q) = (noise(n * d, 5), noise(m * d, 6));
            for (window, ds_min) in [
                (Window::Trailing, 0),
                (Window::Trailing, 3),
                (Window::Centred, 0),
            ] {
                let exhaustive = params(window, ds_min, None);
                let src = TemplateDifferences::new(
                    TemplatesRef::U8(&r),
                    TemplatesRef::U8(&q),
                    d,
                    &exhaustive,
                )
                .unwrap();
                let want = bits(&run(&src, &exhaustive, SimdLevel::SCALAR, 1));
                for level in SimdLevel::available() {
                    for k in [n, n + 1, 10 * n] {
                        let got = run(&src, &params(window, ds_min, Some(k)), level, 2);
                        assert_eq!(bits(&got), want, "n={n} k={k} {window:?} {level:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn results_do_not_depend_on_threads_or_level_and_stay_valid() {
        let (n, m, d) = (301usize, 2100usize, 40usize);
        let (r, q) = (noise(n * d, 7), noise(m * d, 8));
        let p0 = params(Window::Trailing, 0, None);
        let src =
            TemplateDifferences::new(TemplatesRef::U8(&r), TemplatesRef::U8(&q), d, &p0).unwrap();
        let exhaustive = run(&src, &p0, SimdLevel::best(), 2);
        for k in [1, 4, 40] {
            let p = params(Window::Trailing, 0, Some(k));
            let want = bits(&run(&src, &p, SimdLevel::SCALAR, 1));
            for level in SimdLevel::available() {
                for threads in [1, 2, 3] {
                    assert_eq!(
                        bits(&run(&src, &p, level, threads)),
                        want,
                        "k={k} {level:?}"
                    );
                }
            }
            // A subset of the anchors: never a better score than the exhaustive best, the
            // same score wherever the same anchor wins.
            let got = run(&src, &p, SimdLevel::best(), 2);
            for j in 0..m {
                let (a, b) = (got.reference_index[j], exhaustive.reference_index[j]);
                assert_eq!(a < 0, b < 0, "query {j}");
                if a >= 0 {
                    assert!(a < n as i64 && got.score[j] >= exhaustive.score[j]);
                    if a == b {
                        assert_eq!(got.score[j].to_bits(), exhaustive.score[j].to_bits());
                    }
                }
            }
        }
    }

    #[test]
    fn refused_where_it_cannot_work() {
        let (n, d) = (50usize, 16usize);
        let r = noise(n * d, 9);
        let p = params(Window::Trailing, 0, Some(5));
        let src =
            TemplateDifferences::new(TemplatesRef::U8(&r), TemplatesRef::U8(&r), d, &p).unwrap();
        let shard = Job {
            q0: 0,
            q1: n,
            a0: 0,
            a1: n / 2,
            budget: usize::MAX,
        };
        let refused = |job: &Job| {
            let e = run_job(&src, &p, 5, job, SimdLevel::SCALAR, 1, &mut |_, _| Ok(()));
            e.unwrap_err().to_string()
        };
        let e = refused(&shard);
        assert!(e.contains("candidates"), "{e}");
        let e = refused(&Job {
            a1: n,
            budget: 10,
            ..shard
        });
        assert!(e.contains("max_memory"), "{e}");
        let mut oss = p.clone();
        oss.enhance = EnhanceMode::OpenSeqSlam;
        assert!(oss
            .validate()
            .unwrap_err()
            .to_string()
            .contains("candidates"));
        assert!(crate::params::check_candidates(0, &p).is_err());
    }

    #[test]
    fn coarse_sums_stay_exact_or_are_refused() {
        // 2048-value templates: any window up to about a million references.
        assert!(check_lengths(2048, 2048, 10).is_ok());
        assert!(check_lengths(2048, 2048, 1_000_000).is_ok());
        assert!(check_lengths(2048, 2048, 1_200_000).is_err());
        // The float32 SAD is exact below 2^24: 255 x 65,793 coarse values is, 65,794 not.
        assert!(check_lengths(8 * 65_794, 8 * 65_794, 0).is_err());
        assert!(check_lengths(8 * 65_793, 8 * 65_793, 0).is_ok());
        // With lateral shifts runs stay within grid columns: columns of 9 values make two
        // coarse values each (80,000 for 360,000 values, where whole templates make 45,000).
        assert!(check_lengths(9 * 40_000, 9 * 40_000, 0).is_ok());
        assert!(check_lengths(9 * 40_000, 9, 0).is_err());
        let e = check_lengths(8 * 65_794, 8 * 65_794, 10)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("candidates") && e.contains("526344 values"),
            "{e}"
        );
    }
}

mod descriptors {
    use crate::blocked::raw_matrix;
    use crate::descriptors::Metric;
    use crate::differences::DescriptorDifferences;
    use crate::error::Result;
    use crate::simd::SimdLevel;

    /// Distances `[queries, references]` through the pipeline's own source.
    fn distance_matrix(
        q: &[f32],
        r: &[f32],
        dim: usize,
        metric: Metric,
        level: SimdLevel,
        n_threads: usize,
    ) -> Result<Vec<f32>> {
        let src = DescriptorDifferences::new(r, q, dim, metric)?;
        raw_matrix(&src, level, n_threads, &mut |_, _| Ok(()))
    }

    #[test]
    fn metrics_on_known_vectors() {
        let q = [1.0f32, 0.0, 0.0, 2.0];
        let r = [0.0f32, 3.0, 1.0, 0.0];
        let cos = distance_matrix(&q, &r, 2, Metric::Cosine, SimdLevel::SCALAR, 1).unwrap();
        assert!(
            (cos[0] - 1.0).abs() < 1e-6
                && cos[1].abs() < 1e-6
                && cos[2].abs() < 1e-6
                && (cos[3] - 1.0).abs() < 1e-6
        );
        let l2 = distance_matrix(&q, &r, 2, Metric::Euclidean, SimdLevel::SCALAR, 2).unwrap();
        assert!((l2[0] - 10f32.sqrt()).abs() < 1e-5 && l2[1].abs() < 1e-6);
        let sad = distance_matrix(&q, &r, 2, Metric::Sad, SimdLevel::SCALAR, 1).unwrap();
        assert_eq!(sad, vec![2.0, 0.0, 0.5, 1.5]);
        assert_eq!(
            distance_matrix(&[0.0, 0.0], &r, 2, Metric::Cosine, SimdLevel::SCALAR, 1)
                .unwrap_err()
                .name,
            "query"
        );
    }
}

mod normalisation {
    use crate::enhance::EnhanceMode;
    use crate::simd::SimdLevel;
    use crate::stages::normalise_neighbourhood;

    #[test]
    fn openseqslam_constant_window_is_inf_and_min_is_zero() {
        let mut m = vec![1.0f32; 20];
        m.extend((0..20).map(|i| i as f32));
        normalise_neighbourhood(
            &mut m,
            20,
            10,
            EnhanceMode::OpenSeqSlam,
            SimdLevel::SCALAR,
            2,
            &mut |_, _| Ok(()),
        )
        .unwrap();
        assert!(m[..20].iter().all(|v| v.is_infinite()));
        let min = m[20..].iter().copied().fold(f32::INFINITY, f32::min);
        assert_eq!(min, 0.0);
    }
}

mod shards {
    use crate::blocked::{run_job, Shift};
    use crate::differences::TemplateDifferences;
    use crate::job::{merge_shards, Job, ShardPartials};
    use crate::params::tests_support::paper_settings;
    use crate::search::Matches;
    use crate::simd::SimdLevel;
    use crate::templates::TemplatesRef;
    use crate::testutil::noise;

    fn bits(m: &Matches) -> Vec<(i64, u32, u32, bool)> {
        (0..m.score.len())
            .map(|i| {
                (
                    m.reference_index[i],
                    m.score[i].to_bits(),
                    m.ratio[i].to_bits(),
                    m.matched[i],
                )
            })
            .collect()
    }

    #[test]
    fn shards_merge_to_the_whole_search_and_bad_shards_are_refused() {
        let (n, m, d) = (90usize, 40usize, 24usize);
        let (r, q) = (noise(n * d, 11), noise(m * d, 12));
        let p = paper_settings().compile().unwrap();
        let src =
            TemplateDifferences::new(TemplatesRef::U8(&r), TemplatesRef::U8(&q), d, &p).unwrap();
        let run = |a0, a1, edges| {
            let job = Job {
                q0: 0,
                q1: m,
                a0,
                a1,
                budget: usize::MAX,
            };
            let res = run_job(
                &src,
                &p,
                &job,
                Shift::Off,
                edges,
                None,
                SimdLevel::SCALAR,
                1,
                &mut |_, _| Ok(()),
            );
            ShardPartials::of_job(a0, a1, &res.unwrap())
        };
        let whole = run(0, n, false);
        let want = merge_shards(&[whole.columns()], &p).unwrap();
        let (left, right) = (run(0, 37, true), run(37, n, true));
        let got = merge_shards(&[left.columns(), right.columns()], &p).unwrap();
        assert_eq!(bits(&got), bits(&want));
        // Not consecutive from 0, edges missing, partials from another shard.
        let e = merge_shards(&[right.columns()], &p).unwrap_err();
        assert!(e.name == "shards" && e.expected.contains("after 0"), "{e}");
        let no_edges = ShardPartials {
            a0: 37,
            a1: n,
            ..whole.clone()
        };
        let e = merge_shards(&[left.columns(), no_edges.columns()], &p).unwrap_err();
        assert_eq!(e.name, "shards");
        let swapped = ShardPartials {
            a0: 0,
            a1: 37,
            ..right.clone()
        };
        let moved = ShardPartials {
            a0: 37,
            a1: n,
            ..left.clone()
        };
        let e = merge_shards(&[swapped.columns(), moved.columns()], &p).unwrap_err();
        assert!(e.expected.contains("is not"), "{e}");
    }
}

mod patch_hog {
    use crate::blocked::match_source;
    use crate::differences::TemplateDifferences;
    use crate::frames::FrameShape;
    use crate::params::tests_support::paper_settings;
    use crate::params::{FeatureKind, Settings};
    use crate::search::Matches;
    use crate::simd::SimdLevel;
    use crate::stages::make_templates;
    use crate::templates::Templates;
    use crate::testutil::noise;

    fn templates(frames: &[u8], n: usize, p: &crate::params::Params) -> Templates {
        let shape = FrameShape {
            n,
            height: 16,
            width: 24,
        };
        make_templates(
            frames,
            shape,
            p.front_end(),
            p.template_type,
            p.columns(),
            SimdLevel::best(),
            2,
            &mut |_, _| Ok(()),
        )
        .unwrap()
    }

    fn run(
        r: &Templates,
        q: &Templates,
        d: usize,
        p: &crate::params::Params,
        keep: bool,
    ) -> crate::blocked::Output {
        let src = TemplateDifferences::new(r.as_ref(), q.as_ref(), d, p).unwrap();
        match_source(&src, p, 1 << 16, keep, SimdLevel::best(), 2, &mut |_, _| {
            Ok(())
        })
        .unwrap()
    }

    #[test]
    fn patch_hog_keeps_per_query_the_lower_part() {
        let (n, m) = (70usize, 50usize);
        let (fr, fq) = (noise(n * 16 * 24, 21), noise(m * 16 * 24, 22));
        let s = Settings {
            features: FeatureKind::PatchHog,
            patch_hog_frame: Some((16, 24)),
            hog_cell: 4,
            ..paper_settings()
        };
        let p = s.compile().unwrap();
        let (pa, pb, dp) = p.parts().unwrap();
        assert_eq!(dp, 16 * 24);
        let (rt, qt) = (templates(&fr, n, &p), templates(&fq, m, &p));
        let d = rt.len() / n;
        // The template is the patch template followed by the HOG template.
        let (ra, rb) = (templates(&fr, n, &pa), templates(&fr, n, &pb));
        let (Templates::U8(all), Templates::U8(a), Templates::U8(b)) = (&rt, &ra, &rb) else {
            panic!()
        };
        assert_eq!(d, dp + b.len() / n);
        assert_eq!(&all[..d], &[&a[..dp], &b[..d - dp]].concat()[..]);
        let got = run(&rt, &qt, d, &p, true);
        let oa = run(&ra, &templates(&fq, m, &pa), dp, &pa, true);
        let ob = run(&rb, &templates(&fq, m, &pb), d - dp, &pb, true);
        // Debug text: the NaN of queries without a sequence compare equal.
        let want = Matches::lower(&oa.matches, &ob.matches).unwrap();
        assert_eq!(format!("{:?}", got.matches), format!("{want:?}"));
        assert!(oa.matches.score != ob.matches.score, "both parts differ");
        let min: Vec<f32> = oa
            .normalised
            .unwrap()
            .iter()
            .zip(ob.normalised.unwrap())
            .map(|(x, y)| x.min(y))
            .collect();
        assert_eq!(got.normalised.unwrap(), min);
        assert_eq!(got.difference, oa.difference);
        // Frames of another size than the declared one are refused, naming frames.
        let other = FrameShape {
            n,
            height: 24,
            width: 16,
        };
        let e = make_templates(
            &fr,
            other,
            p.front_end(),
            p.template_type,
            p.columns(),
            SimdLevel::SCALAR,
            1,
            &mut |_, _| Ok(()),
        );
        assert_eq!(e.unwrap_err().name, "frames");
        // Jobs and localiser states take one front end: the callers run the parts.
        let src = TemplateDifferences::new(rt.as_ref(), qt.as_ref(), d, &p).unwrap();
        let job = crate::job::Job {
            q0: 0,
            q1: m,
            a0: 0,
            a1: n,
            budget: usize::MAX,
        };
        let e = crate::blocked::run_job(
            &src,
            &p,
            &job,
            crate::blocked::Shift::Off,
            false,
            None,
            SimdLevel::SCALAR,
            1,
            &mut |_, _| Ok(()),
        );
        assert_eq!(e.unwrap_err().name, "features");
    }
}
