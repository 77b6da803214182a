//! The pair kernel S −= WᵀY (9-parameter cameras) in the cache levels, and
//! a layout without the scalar ninth column (round 7 of issue 14,
//! BENCHMARKS.md). Build and run:
//!   rustc -C opt-level=3 -C codegen-units=1 pair_kernel.rs -o /tmp/pair_kernel
//!   /tmp/pair_kernel BLOCKS OBSERVATIONS   # 16 4 (L1), 630 4 (L2), 4000 4 (L3)
use std::time::Instant;
const D: usize = 9;
#[inline(always)]
fn sub3(s: f64, w: [f64; 3], y: [f64; 3]) -> f64 {
    (-w[2]).mul_add(y[2], (-w[1]).mul_add(y[1], (-w[0]).mul_add(y[0], s)))
}
#[target_feature(enable = "avx2,fma")]
unsafe fn row_major(s: &mut [f64], pairs: &[(u32, u32, u32)], w: &[f64], y: &[f64]) {
    for &(p, i, j) in pairs {
        let s = &mut s[p as usize * 81..p as usize * 81 + 81];
        let w = &w[i as usize * 27..i as usize * 27 + 27];
        let y = &y[j as usize * 27..j as usize * 27 + 27];
        let (y0, y1, y2) = (&y[..D], &y[D..2 * D], &y[2 * D..]);
        for k in 0..D {
            let wk = [w[k], w[D + k], w[2 * D + k]];
            let row = &mut s[k * D..(k + 1) * D];
            for l in 0..D {
                row[l] = sub3(row[l], wk, [y0[l], y1[l], y2[l]]);
            }
        }
    }
}
#[target_feature(enable = "avx2,fma")]
unsafe fn split(s: &mut [f64], pairs: &[(u32, u32, u32)], w: &[f64], y: &[f64]) {
    const M: usize = 8;
    for &(p, i, j) in pairs {
        let s = &mut s[p as usize * 81..p as usize * 81 + 81];
        let w = &w[i as usize * 27..i as usize * 27 + 27];
        let y = &y[j as usize * 27..j as usize * 27 + 27];
        let (y0, y1, y2) = (&y[..D], &y[D..2 * D], &y[2 * D..]);
        let (main, tail) = s.split_at_mut(D * M);
        for k in 0..D {
            let wk = [w[k], w[D + k], w[2 * D + k]];
            let row = &mut main[k * M..(k + 1) * M];
            for l in 0..M {
                row[l] = sub3(row[l], wk, [y0[l], y1[l], y2[l]]);
            }
        }
        let yc = [y0[M], y1[M], y2[M]];
        for r in 0..D {
            tail[r] = sub3(tail[r], [w[r], w[D + r], w[2 * D + r]], yc);
        }
    }
}
fn main() {
    let npairs_pool: usize = std::env::args().nth(1).unwrap().parse().unwrap();
    let nobs: usize = std::env::args().nth(2).unwrap().parse().unwrap();
    let mut rng = 12345u64;
    let mut next = || { rng ^= rng << 13; rng ^= rng >> 7; rng ^= rng << 17; rng };
    let w: Vec<f64> = (0..nobs * 27).map(|_| (next() % 1000) as f64 / 997.0).collect();
    let y: Vec<f64> = (0..nobs * 27).map(|_| (next() % 1000) as f64 / 991.0).collect();
    let pairs: Vec<(u32, u32, u32)> = (0..200000).map(|_| ((next() % npairs_pool as u64) as u32, (next() % nobs as u64) as u32, (next() % nobs as u64) as u32)).collect();
    let mut s1 = vec![0.0; npairs_pool * 81];
    let mut s2 = vec![0.0; npairs_pool * 81];
    for rep in 0..3 {
        let t = Instant::now();
        for _ in 0..10 { unsafe { row_major(&mut s1, &pairs, &w, &y) } }
        let a = t.elapsed().as_secs_f64();
        let t = Instant::now();
        for _ in 0..10 { unsafe { split(&mut s2, &pairs, &w, &y) } }
        let b = t.elapsed().as_secs_f64();
        let f = 10.0 * 200000.0 * 243.0;
        println!("rep {rep}: row-major {:.2} GFMA/s, split {:.2} GFMA/s, ratio {:.3}", f / a / 1e9, f / b / 1e9, a / b);
    }
    // same bits
    let mut ok = true;
    for p in 0..npairs_pool { for r in 0..9 { for c in 0..9 {
        let a = s1[p*81 + r*9 + c];
        let b = if c < 8 { s2[p*81 + r*8 + c] } else { s2[p*81 + 72 + r] };
        if a.to_bits() != b.to_bits() { ok = false; }
    }}}
    println!("same bits: {ok}");
}
