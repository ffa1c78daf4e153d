//! Arithmetic kernels with a fixed evaluation order, shared by the plain-Rust forward passes
//! (the LSTM's [`crate::surrogate::fast`] and the agents' MLPs): no fused multiply-add, no
//! reordered sums, and an `exp` built from +, *, / and bit casts, so that every target (native
//! and wasm) computes the same bits.

/// Defines `$name`, which runs `$portable` (an `#[inline(always)]` method taking the same
/// arguments) compiled for AVX-512 or AVX2 when the CPU has them (picked at run time), else as
/// built. The kernels here do the same IEEE operations in the same order at every width and fuse
/// no multiply-add, so every build gives the same bits (and those of wasm). The receiver is
/// written with its type (`self: &FastLstm`), which the per-width functions take as an argument.
macro_rules! simd_dispatch {
    ($(#[$doc:meta])* $vis:vis fn $name:ident(self: $sty:ty $(, $arg:ident : $ty:ty)*) -> $ret:ty => $portable:ident) => {
        $(#[$doc])*
        $vis fn $name(self: $sty $(, $arg: $ty)*) -> $ret {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f")]
                unsafe fn avx512(s: $sty $(, $arg: $ty)*) -> $ret {
                    s.$portable($($arg),*)
                }
                #[target_feature(enable = "avx2")]
                unsafe fn avx2(s: $sty $(, $arg: $ty)*) -> $ret {
                    s.$portable($($arg),*)
                }
                if std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU has AVX-512F.
                    return unsafe { avx512(self $(, $arg)*) };
                }
                if std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU has AVX2.
                    return unsafe { avx2(self $(, $arg)*) };
                }
            }
            self.$portable($($arg),*)
        }
    };
}
pub(crate) use simd_dispatch;

/// `y += a x`: every `y_r` accumulates in the same order on every target, and the loop
/// vectorises without reordering any sum.
#[inline(always)]
pub fn axpy(a: f32, x: &[f32], y: &mut [f32]) {
    for (y, x) in y.iter_mut().zip(x) {
        *y += a * x;
    }
}

/// `y += xᵀ W` for `W` stored `[x.len(), y.len()]` row-major: the same sums, in the same order,
/// as [`axpy`] over the rows of `W` (every `y_j` adds `x_0 W_0j`, then `x_1 W_1j`, ...), but
/// `y` is worked through in tiles held in registers instead of being read and written once
/// per row.
#[inline(always)]
pub fn gemv_acc(x: &[f32], w: &[f32], y: &mut [f32]) {
    // A tile is as wide as the registers hold: 8 x 16 lanes natively (AVX-512's 32 registers),
    // 4 x 4 lanes in wasm (128-bit SIMD, whose engines map to 16 registers). The width changes
    // which products are in flight together, never the order of any one sum.
    const TILE: usize = if cfg!(target_arch = "wasm32") { 16 } else { 128 };
    let n = y.len();
    assert_eq!(w.len(), x.len() * n, "gemv shape");
    let mut j0 = 0;
    while j0 + TILE <= n {
        let mut acc = [0.0f32; TILE];
        acc.copy_from_slice(&y[j0..j0 + TILE]);
        for (xi, row) in x.iter().zip(w.chunks_exact(n)) {
            let row = &row[j0..j0 + TILE];
            for l in 0..TILE {
                acc[l] += xi * row[l];
            }
        }
        y[j0..j0 + TILE].copy_from_slice(&acc);
        j0 += TILE;
    }
    if j0 < n {
        for (xi, row) in x.iter().zip(w.chunks_exact(n)) {
            axpy(*xi, &row[j0..], &mut y[j0..]);
        }
    }
}

/// `Y += X W` for a batch: `X` `[b, d]`, `W` `[d, n]`, `Y` `[b, n]`, row-major. Every `Y_rj`
/// sums its terms in the order [`gemv_acc`] does (so each row gets the bits it would alone);
/// rows go through in groups of 4 that share each tile of `W` while it is in registers.
#[inline(always)]
pub fn gemm_acc(x: &[f32], d: usize, w: &[f32], y: &mut [f32]) {
    const ROWS: usize = 4;
    const TILE: usize = 64;
    let n = w.len() / d.max(1);
    assert!(d > 0 && w.len() == d * n && x.len().is_multiple_of(d) && y.len() == x.len() / d * n, "gemm shape");
    let b = x.len() / d;
    let mut r0 = 0;
    while r0 + ROWS <= b {
        let xs = &x[r0 * d..(r0 + ROWS) * d];
        let ys = &mut y[r0 * n..(r0 + ROWS) * n];
        let mut j0 = 0;
        while j0 + TILE <= n {
            // Four named accumulators (not an array of them), which the compiler keeps in
            // vector registers.
            let tile = |r: usize| -> [f32; TILE] { ys[r * n + j0..r * n + j0 + TILE].try_into().expect("tile") };
            let (mut a0, mut a1, mut a2, mut a3) = (tile(0), tile(1), tile(2), tile(3));
            for (i, row) in w.chunks_exact(n).enumerate() {
                let row: &[f32; TILE] = row[j0..j0 + TILE].try_into().expect("tile");
                let (x0, x1, x2, x3) = (xs[i], xs[d + i], xs[2 * d + i], xs[3 * d + i]);
                for l in 0..TILE {
                    a0[l] += x0 * row[l];
                    a1[l] += x1 * row[l];
                    a2[l] += x2 * row[l];
                    a3[l] += x3 * row[l];
                }
            }
            for (r, a) in [a0, a1, a2, a3].iter().enumerate() {
                ys[r * n + j0..r * n + j0 + TILE].copy_from_slice(a);
            }
            j0 += TILE;
        }
        if j0 < n {
            for r in 0..ROWS {
                for (xi, row) in xs[r * d..(r + 1) * d].iter().zip(w.chunks_exact(n)) {
                    axpy(*xi, &row[j0..], &mut ys[r * n + j0..(r + 1) * n]);
                }
            }
        }
        r0 += ROWS;
    }
    for r in r0..b {
        gemv_acc(&x[r * d..(r + 1) * d], w, &mut y[r * n..(r + 1) * n]);
    }
}

/// `sum_i a_i b_i` in a fixed order: 8 interleaved partial sums, then a fixed tree.
#[inline(always)]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let chunks = a.len() / 8;
    for k in 0..chunks {
        let (x, y) = (&a[k * 8..k * 8 + 8], &b[k * 8..k * 8 + 8]);
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    for i in chunks * 8..a.len() {
        acc[0] += a[i] * b[i];
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]))
}

/// `e^x` for f32: `x = n ln 2 + r`, `|r| <= ln2 / 2`, `e^r` by its Taylor polynomial to r^6,
/// times `2^n` assembled in the exponent bits. Clamped to [-87, 88] (no inf, no denormals).
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    const LOG2E: f32 = core::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    const ROUND: f32 = 12_582_912.0; // 1.5 * 2^23: adding and subtracting it rounds to an integer
    let x = x.clamp(-87.0, 88.0);
    let n = (x * LOG2E + ROUND) - ROUND;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let p = 1.0 + r * (1.0 + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    // SAFETY: the clamp bounds n to [-126, 127], an exact integer, so the cast is in range (and
    // compiles to one conversion instead of a saturating one, which keeps the loop vectorised).
    let n = unsafe { n.to_int_unchecked::<i32>() };
    p * f32::from_bits(((n + 127) as u32) << 23)
}

/// The logistic function `1 / (1 + e^-x)`.
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

/// `tanh x = 1 - 2 / (1 + e^{2x})`, which saturates cleanly at both ends.
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    1.0 - 2.0 / (1.0 + exp(2.0 * x))
}
