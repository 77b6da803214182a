//! Issue 15's memory bound, as a test: on 1 MiB inputs made of the smallest
//! records each format allows, no reader allocates more than 8 × its input
//! (plus 1 MiB) at any one time, counting the scene's conversion to a
//! problem as `lieba solve` makes it. The same inputs as
//! `fuzz/alloc_probes.py`, run through the fuzz targets' entry points
//! (`lieba::io::fuzzing`), metered by a counting allocator. docs/fuzzing.md
//! has the figures.

use lieba::io::fuzzing as f;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering::Relaxed};

struct Counting;

static CURRENT: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

fn grew(n: usize) {
    let now = CURRENT.fetch_add(n, Relaxed) + n;
    PEAK.fetch_max(now, Relaxed);
}

// SAFETY: forwards to `System` and only counts sizes.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            grew(layout.size());
        }
        p
    }
    unsafe fn dealloc(&self, p: *mut u8, layout: Layout) {
        unsafe { System.dealloc(p, layout) };
        CURRENT.fetch_sub(layout.size(), Relaxed);
    }
    unsafe fn realloc(&self, p: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let q = unsafe { System.realloc(p, layout, new_size) };
        if !q.is_null() {
            CURRENT.fetch_sub(layout.size(), Relaxed);
            grew(new_size);
        }
        q
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

const N: usize = 1 << 20;

fn repeat(head: &[u8], record: &[u8], times: usize, tail: &[u8]) -> Vec<u8> {
    let mut v = Vec::with_capacity(head.len() + record.len() * times + tail.len());
    v.extend_from_slice(head);
    for _ in 0..times {
        v.extend_from_slice(record);
    }
    v.extend_from_slice(tail);
    v
}

fn element(ty: u32, payload: &[u8]) -> Vec<u8> {
    let mut v = ty.to_le_bytes().to_vec();
    v.extend((payload.len() as u32).to_le_bytes());
    v.extend_from_slice(payload);
    v.resize(v.len() + (8 - payload.len() % 8) % 8, 0);
    v
}

/// (reader, what the input is made of, the input, its entry point, and the
/// error it ends in when it is read whole and then refused: `None` when it
/// must be read, converted and checked without error).
type Probe = (
    &'static str,
    &'static str,
    Vec<u8>,
    fn(&[u8]) -> lieba::Result<()>,
    Option<&'static str>,
);

fn probes() -> Vec<Probe> {
    let sep = f::SEPARATOR;
    let no = N / 8;
    let nv = N / 9;
    let cam = b"500 0 0\n1 0 0\n0 1 0\n0 0 1\n0 0 0\n";
    let mut bundler_head = b"# Bundle file v0.3\n1 1\n".to_vec();
    bundler_head.extend_from_slice(cam);
    bundler_head.extend(format!("0 0 -5\n1 2 3\n{nv}\n").bytes());
    let mut colmap = b"1 SIMPLE_PINHOLE 10 10 1 2 3\n".to_vec();
    colmap.extend_from_slice(sep);
    colmap.extend_from_slice(b"1 1 0 0 0 0 0 0 1 a\n");
    let mut colmap_tail = b"\n".to_vec();
    colmap_tail.extend_from_slice(sep);
    let mut bin_cams = 1u64.to_le_bytes().to_vec();
    for v in [1i32.to_le_bytes(), 0i32.to_le_bytes()] {
        bin_cams.extend(v);
    }
    for v in [10u64, 10] {
        bin_cams.extend(v.to_le_bytes());
    }
    for v in [1f64, 2.0, 3.0] {
        bin_cams.extend(v.to_le_bytes());
    }
    let mut image = 1i32.to_le_bytes().to_vec();
    for v in [1f64, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0] {
        image.extend(v.to_le_bytes());
    }
    image.extend(1i32.to_le_bytes());
    image.extend_from_slice(b"a\0");
    let mut bin_head = bin_cams.clone();
    bin_head.extend_from_slice(sep);
    bin_head.extend(1u64.to_le_bytes());
    bin_head.extend_from_slice(&image);
    bin_head.extend(((N / 24) as u64).to_le_bytes());
    let mut keypoint = Vec::new();
    keypoint.extend(1f64.to_le_bytes());
    keypoint.extend(2f64.to_le_bytes());
    keypoint.extend((-1i64).to_le_bytes());
    let mut bin_tail = sep.to_vec();
    bin_tail.extend(0u64.to_le_bytes());
    let n_cells = N / 8;
    let mut cells = element(6, &[1, 0, 0, 0, 0, 0, 0, 0]);
    let mut dims = 1i32.to_le_bytes().to_vec();
    dims.extend((n_cells as i32).to_le_bytes());
    cells.extend(element(5, &dims));
    cells.extend(element(1, b"P"));
    let mut empty = 14u32.to_le_bytes().to_vec();
    empty.extend(0u32.to_le_bytes());
    let mut mat = b"MATLAB 5.0 MAT-file, probe".to_vec();
    mat.resize(116, b' ');
    mat.extend([0u8; 8]);
    mat.extend(0x0100u16.to_le_bytes());
    mat.extend_from_slice(b"IM");
    let cells = repeat(&cells, &empty, n_cells, b"");
    mat.extend(element(14, &cells));
    let bal = repeat(
        format!("1 1 {no}\n").as_bytes(),
        b"0 0 1 2\n",
        no,
        b"0 0 0 0 0 0 1 0 0\n0 0 -5\n",
    );
    // Views that all reuse key 0, and one view whose key takes the slots
    // a file of this size may have (bundler.rs, BYTES_PER_SLOT): the keys
    // are kept, and both cost memory.
    let mut keyed = repeat(&bundler_head, b"0 0 1 2\n", nv - 1, b"0 KKKKKKK 1 2\n");
    let allowed = keyed.len() / 8 + (1 << 15);
    let key = format!("{:07}", allowed - nv - 1);
    let at = keyed.len() - 12;
    keyed[at..at + 7].copy_from_slice(key.as_bytes());
    vec![
        (
            "bundler",
            "reused keys and a key at the limit",
            keyed,
            f::bundler,
            None,
        ),
        (
            "bal",
            // One camera observing one point N times: N residuals of one
            // block (read; the scene a converter would make of them is
            // not the reader's).
            "observations '0 0 1 2'",
            bal,
            f::bal_read,
            None,
        ),
        (
            "bundler",
            "views '0 0 1 2' of one point",
            repeat(&bundler_head, b"0 0 1 2\n", nv, b""),
            f::bundler,
            None,
        ),
        (
            "colmap_text",
            "keypoints '1 2 -1'",
            repeat(&colmap, b"1 2 -1 ", N / 7, &colmap_tail),
            f::colmap_text,
            None,
        ),
        (
            "colmap_bin",
            "keypoints",
            repeat(&bin_head, &keypoint, N / 24, &bin_tail),
            f::colmap_binary,
            None,
        ),
        (
            "tracks",
            "one frame '1 2'",
            repeat(b"", b"1 2\n", N / 4, b""),
            f::tracks,
            None,
        ),
        (
            "tracks",
            "two frames '-1 -1 1 2'",
            repeat(b"", b"-1 -1 1 2\n", N / 10, b""),
            f::tracks,
            None,
        ),
        (
            "projections_text",
            "rows '1 2 3 4'",
            repeat(b"", b"1 2 3 4\n", 3 * (N / 24), b""),
            f::projections,
            None,
        ),
        (
            "projections_mat",
            "a cell array of empty cells",
            mat,
            f::projections,
            Some("is an empty array"),
        ),
        (
            "matches",
            "lines '1 2 3 4'",
            repeat(b"", b"1 2 3 4\n", N / 8, b""),
            f::matches,
            None,
        ),
    ]
}

#[test]
fn no_reader_allocates_beyond_eight_times_its_input() {
    // One test, so that nothing else allocates while a reader is metered.
    let mut report = Vec::new();
    for (reader, what, input, read, refusal) in probes() {
        let base = CURRENT.load(Relaxed);
        PEAK.store(base, Relaxed);
        let result = read(&input);
        let peak = PEAK.load(Relaxed) - base;
        let ratio = peak as f64 / input.len() as f64;
        report.push(format!("{reader:17} {what:32} {peak:>10} B  {ratio:5.2} x"));
        match (result, refusal) {
            (Ok(()), None) => {}
            (Err(e), Some(m)) if e.to_string().contains(m) => {}
            (r, _) => panic!("{reader} ({what}): {r:?}, expected {refusal:?}"),
        }
        assert!(
            peak <= 8 * input.len() + (1 << 20),
            "{reader} ({what}): {peak} B at peak for {} B of input\n{}",
            input.len(),
            report.join("\n")
        );
    }
    println!("{}", report.join("\n"));
}
