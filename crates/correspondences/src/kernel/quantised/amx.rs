//! The int8 first pass on Intel AMX: the same quantised codes, integers and
//! f32 steps as the VNNI pass ([`super`]), with the dot products taken by the
//! tile unit instead of `vpdpbusd`.
//!
//! One `tdpbssd` multiplies a tile of 16 rows × up to 64 code bytes of `a`
//! by a tile of up to 16 rows × 64 code bytes of `b` (both s8: the tile unit
//! multiplies signed by signed, so no offset and correction as for
//! `vpdpbusd`) into 16 × 16 exact i32 dot products `D`, the VNNI pass's
//! integers. `b`'s panels are already in the
//! layout the second operand wants (`[group][column][4 codes]`, one 64-byte
//! row per group of four dimensions), so they load as they are; `a` needs its
//! codes row by row ([`by_row`]: each row's bytes contiguous, rows padded to
//! whole tiles of `TR`). A tile of the pass (`TR = 24` rows × up to `TP`
//! panels) is one block of 16 rows and one of 8 per panel, two panels at a
//! time ([`pair_dots`], two sets of accumulators so one panel's products
//! need not wait for the other's stores). For 32-d rows a panel costs one
//! tile load of `b`, two `tdpbssd` and two stores (the rows of `a` stay
//! loaded across the tile), where VNNI needs 8 `vpdpbusd` and 8 broadcasts
//! per 16 distances. The integers are stored (`tilestored`) straight into
//! the tile buffer, then converted in place with AVX-512 ([`finish`]):
//! `|a|² + (|b|² + (D · (−2 · step_b)) · step_a)`, rounded in the same
//! order, so every value, and hence the error bound, is the VNNI pass's bit
//! for bit. The stores (about 2.7 cycles per 64-byte row here) cost more
//! than the products.
//!
//! Rows of more than 64 code bytes take one `tdpbssd` per chunk of 64; one
//! tile shape serves every chunk, so AMX takes rows of at most 64 code bytes
//! or of a multiple of 64 ([`fits`]: dimensions up to 64, 128, 192, …);
//! other dimensions run on VNNI. Tiles are per-thread state: a pass
//! configures them on entry and releases them on exit ([`Loaded`]), so
//! passes on any number of threads are independent.
//!
//! Used only where the CPU reports AMX-TILE and AMX-INT8, the OS enables the
//! tile state (XCR0) and grants it to the process (`arch_prctl`), palette 1
//! has the usual 8 tiles of 16 × 64 bytes, and a probe multiplication gives
//! the expected integers ([`usable`]); Linux on x86-64 only.

use std::arch::asm;
use std::sync::OnceLock;

use super::super::TC;
use super::{GROUP, NB, Panels, TR, TileBuf, Tiles};

/// Code bytes per `tdpbssd` chunk (a full tile row).
const CHUNK: usize = 64;

/// Row bytes of the tile buffer (`TC` f32), the stride of the stores.
pub(crate) const BUF_STRIDE: usize = TC * 4;

/// Rows of the lower block of a tile of the pass.
pub(crate) const LOW: usize = TR - NB;

/// The tiles: accumulators (16 and 8 rows × 16 i32) of an even and an odd
/// panel, the rows of `a` (16 and 8), the two panels' code rows.
const C_HI: u8 = 0;
const C_LO: u8 = 1;
const C_HI_ODD: u8 = 2;
const C_LO_ODD: u8 = 3;
const A_HI: u8 = 4;
const A_LO: u8 = 5;
const B_EVEN: u8 = 6;
const B_ODD: u8 = 7;

/// Whether the AMX pass can run in this process (probed once).
pub(crate) fn usable() -> bool {
    static USABLE: OnceLock<bool> = OnceLock::new();
    *USABLE.get_or_init(probe)
}

/// The CPUID, XCR0 and `arch_prctl` checks, then one small multiplication
/// checked against plain integer sums.
fn probe() -> bool {
    use std::arch::x86_64::{__cpuid, __cpuid_count, _xgetbv};
    if !super::avx512_vnni() || !cfg!(target_os = "linux") {
        return false;
    }
    let max_leaf = __cpuid(0).eax;
    if max_leaf < 0x1d {
        return false;
    }
    let (leaf1, leaf7) = (__cpuid(1), __cpuid_count(7, 0));
    let osxsave = leaf1.ecx & (1 << 27) != 0;
    let (tile, int8) = (leaf7.edx & (1 << 24) != 0, leaf7.edx & (1 << 25) != 0);
    if !(osxsave && tile && int8) {
        return false;
    }
    // SAFETY: OSXSAVE is set, so XGETBV is enabled.
    let xcr0 = unsafe { _xgetbv(0) };
    if xcr0 & (3 << 17) != 3 << 17 {
        return false;
    }
    // Palette 1: 8 tiles of 1 KiB, 64 bytes × 16 rows.
    // Leaf 0x1d exists (max_leaf checked above).
    let (palettes, p1) = (__cpuid_count(0x1d, 0), __cpuid_count(0x1d, 1));
    if palettes.eax < 1
        || p1.eax >> 16 != 1024
        || p1.ebx & 0xffff != 64
        || p1.ebx >> 16 < 8
        || p1.ecx & 0xffff < 16
    {
        return false;
    }
    if !request_tile_data() {
        return false;
    }
    probe_product()
}

/// Asks Linux for the tile data state: `arch_prctl(ARCH_REQ_XCOMP_PERM,
/// XFEATURE_XTILEDATA)`; true on success.
fn request_tile_data() -> bool {
    const ARCH_PRCTL: i64 = 158;
    const ARCH_REQ_XCOMP_PERM: i64 = 0x1023;
    const XFEATURE_XTILEDATA: i64 = 18;
    let ret: i64;
    // SAFETY: the arch_prctl system call with two integer arguments; it
    // reads and writes no memory of ours, and the kernel clobbers only rcx
    // and r11 (declared) besides the result in rax.
    unsafe {
        asm!(
            "syscall",
            inlateout("rax") ARCH_PRCTL => ret,
            in("rdi") ARCH_REQ_XCOMP_PERM,
            in("rsi") XFEATURE_XTILEDATA,
            lateout("rcx") _,
            lateout("r11") _,
            options(nostack),
        );
    }
    ret == 0
}

/// Two panels × 24 rows in one chunk (8 groups, as for 32-d rows) and in
/// two (32 groups), against the plain sums.
fn probe_product() -> bool {
    [8usize, 32].into_iter().all(|groups| {
        let k = groups * GROUP;
        let a: Vec<u8> = (0..TR * k).map(|i| (i * 37 % 255) as u8).collect();
        let b: Vec<u8> = (0..2 * groups * NB * GROUP)
            .map(|i| (i * 53 % 256) as u8)
            .collect();
        let mut buf: TileBuf = [[0.0; TC]; TR];
        let config = TileConfig::new(groups).expect("whole chunks");
        // SAFETY: AMX-TILE is present and granted (checked by `probe`
        // before this runs).
        let tiles = unsafe { config.load_unchecked() };
        let panel = |q: usize| Panel {
            codes: b[q * groups * NB * GROUP..].as_ptr(),
        };
        // SAFETY: `a` holds TR rows of k bytes, `b` two panels of `groups`
        // rows of 64 bytes, `buf` TR rows of TC
        // ≥ 2 · NB values; the tiles are configured for `groups`.
        unsafe {
            if config.chunks == 1 {
                load_rows(&config, a.as_ptr(), 0, true);
            }
            pair_dots(
                &config,
                a.as_ptr(),
                panel(0),
                Some(panel(1)),
                true,
                &mut buf,
                0,
            );
        }
        drop(tiles);
        (0..TR).all(|r| {
            (0..2 * NB).all(|j| {
                let (q, c) = (j / NB, j % NB);
                let dot: i32 = (0..k)
                    .map(|t| {
                        let at = (q * groups + t / GROUP) * NB * GROUP + c * GROUP + t % GROUP;
                        i32::from(a[r * k + t] as i8) * i32::from(b[at] as i8)
                    })
                    .sum();
                buf[r][j].to_bits() as i32 == dot
            })
        })
    })
}

/// The rows of `a`'s codes (`a` built `unsigned`; here signed again, as
/// i8 bits), each `groups · 4` bytes contiguous (zero past `dim`), rows
/// padded with zeros to whole tiles of `TR` (the lower block of the last
/// tile loads them; their sums are never read).
pub(crate) fn by_row(a: &Panels) -> Vec<u8> {
    let k = a.groups * GROUP;
    let mut out = vec![0u8; a.rows.div_ceil(TR) * TR * k];
    // Four codes at a time, as one word (the offset flipped in all four).
    for (i, row) in out.chunks_exact_mut(k).take(a.rows).enumerate() {
        let codes = a.row_codes(i);
        for (word, src) in row.chunks_exact_mut(GROUP).zip(codes.chunks(NB * GROUP)) {
            let w = u32::from_ne_bytes(src[..GROUP].try_into().expect("four codes"));
            word.copy_from_slice(&(w ^ 0x8080_8080).to_ne_bytes());
        }
    }
    out
}

/// Whether the AMX pass takes rows of `groups` groups of four code bytes:
/// one chunk of at most 64 bytes, or whole chunks of 64 (one tile shape
/// for every chunk).
pub(crate) fn fits(groups: usize) -> bool {
    groups * GROUP <= CHUNK || (groups * GROUP).is_multiple_of(CHUNK)
}

/// 64 bytes of palette-1 tile configuration (`ldtilecfg`'s operand).
#[repr(C, align(64))]
pub(crate) struct Palette([u8; 64]);

impl Palette {
    /// Tiles `(t, rows, colsb)`: tile `t` of `rows ≤ 16` rows of `colsb ≤
    /// 64` bytes; the others unused.
    pub(crate) fn new(shapes: &[(u8, usize, usize)]) -> Self {
        let mut bytes = [0u8; 64];
        bytes[0] = 1;
        for &(tile, rows, colsb) in shapes {
            assert!(
                tile < 8 && rows <= 16 && colsb <= 64,
                "a palette-1 tile shape"
            );
            let t = usize::from(tile);
            bytes[16 + 2 * t..18 + 2 * t].copy_from_slice(&(colsb as u16).to_le_bytes());
            bytes[48 + t] = rows as u8;
        }
        Self(bytes)
    }

    /// Configures this thread's tiles until the guard drops (`tilerelease`,
    /// also on unwinding).
    ///
    /// # Safety
    /// AMX-TILE is present, enabled by the OS and granted to the process.
    pub(crate) unsafe fn load(&self) -> Configured<'_> {
        // SAFETY: AMX-TILE is usable (the caller's promise); the bytes are
        // a valid palette-1 configuration (checked shapes, reserved bytes
        // zero).
        unsafe { asm!("ldtilecfg [{}]", in(reg) self.0.as_ptr(), options(nostack)) };
        Configured(std::marker::PhantomData)
    }
}

/// This thread's tiles, configured from a [`Palette`]; released on drop.
pub(crate) struct Configured<'p>(std::marker::PhantomData<&'p Palette>);

impl Drop for Configured<'_> {
    fn drop(&mut self) {
        // SAFETY: AMX-TILE is usable (the promise made when loading);
        // tilerelease only resets the tile state.
        unsafe { asm!("tilerelease", options(nostack)) };
    }
}

/// A palette-1 tile configuration for rows of `groups` groups of four code
/// bytes (taken in `chunks` chunks of `chunk` bytes), loaded for the
/// lifetime of a [`Loaded`] guard ([`TileConfig::load`]).
pub(crate) struct TileConfig {
    palette: Palette,
    chunk: usize,
    chunks: usize,
}

impl TileConfig {
    /// `None` unless [`fits`]`(groups)`.
    pub(crate) fn new(groups: usize) -> Option<Self> {
        if groups == 0 || !fits(groups) {
            return None;
        }
        let k = groups * GROUP;
        let chunk = k.min(CHUNK);
        let palette = Palette::new(&[
            (C_HI, NB, NB * 4),
            (C_LO, LOW, NB * 4),
            (C_HI_ODD, NB, NB * 4),
            (C_LO_ODD, LOW, NB * 4),
            (A_HI, NB, chunk),
            (A_LO, LOW, chunk),
            (B_EVEN, chunk / GROUP, NB * GROUP),
            (B_ODD, chunk / GROUP, NB * GROUP),
        ]);
        Some(Self {
            palette,
            chunk,
            chunks: k / chunk,
        })
    }

    /// Configures this thread's tiles until the guard drops (`tilerelease`,
    /// also on unwinding). Only where [`usable`].
    pub(crate) fn load(&self) -> Loaded<'_> {
        assert!(usable(), "AMX tiles configured where the probe failed");
        // SAFETY: `usable` checked just above.
        unsafe { self.load_unchecked() }
    }

    /// [`TileConfig::load`] without the check.
    ///
    /// # Safety
    /// AMX-TILE is present, enabled by the OS and granted to the process.
    unsafe fn load_unchecked(&self) -> Loaded<'_> {
        Loaded {
            config: self,
            // SAFETY: the caller's promise.
            _tiles: unsafe { self.palette.load() },
        }
    }
}

/// Tiles configured by a [`TileConfig`]; released on drop.
pub(crate) struct Loaded<'c> {
    config: &'c TileConfig,
    _tiles: Configured<'c>,
}

/// Loads tile `$t` with rows of `$stride` bytes from `$ptr`.
macro_rules! tileload {
    ($t:literal, $ptr:expr, $stride:expr) => {
        asm!(
            concat!("tileloadd tmm", $t, ", [{p} + {s}*1]"),
            p = in(reg) $ptr,
            s = in(reg) $stride,
            options(nostack),
        )
    };
}

/// Stores tile `$t` to the tile buffer's rows from `$ptr`.
macro_rules! tilestore {
    ($t:literal, $ptr:expr) => {
        asm!(
            concat!("tilestored [{p} + {s}*1], tmm", $t),
            p = in(reg) $ptr,
            s = in(reg) BUF_STRIDE,
            options(nostack),
        )
    };
}

/// One panel of `b` for [`pair_dots`]: its `groups` code rows of 64 bytes.
#[derive(Clone, Copy)]
struct Panel {
    codes: *const u8,
}

/// Loads the rows of `a` at `a` (row stride `chunk · chunks` bytes), chunk
/// `c`: 16 rows, and 8 more when `lower`.
///
/// # Safety
/// The tiles are configured by `config` on this thread; `a` points to at
/// least 16 (`lower`: 24) rows.
#[inline(always)]
unsafe fn load_rows(config: &TileConfig, a: *const u8, c: usize, lower: bool) {
    let stride = config.chunk * config.chunks;
    // SAFETY: (the caller's shapes) 16 or 24 rows of `chunk` bytes from
    // byte c · chunk of row 0, inside the rows.
    unsafe {
        tileload!("4", a.add(c * config.chunk), stride);
        if lower {
            tileload!("5", a.add(NB * stride + c * config.chunk), stride);
        }
    }
}

/// The dot products `D` of the codes (as i32 bits) of rows `0 .. 16`
/// (`lower`: `0 .. 24`) of `a` with the 16 columns of `even` (and of `odd`
/// when given), stored into `out[r][col0 ..]` (and `out[r][col0 + 16 ..]`).
/// With one chunk, the rows of `a` must be loaded already ([`load_rows`]);
/// with several they are loaded here, chunk by chunk. Two panels at a time
/// give two independent sets of accumulators.
///
/// # Safety
/// The tiles are configured by `config` on this thread; `a` points to at
/// least `TR` rows of `chunk · chunks` bytes, each panel to `chunks · chunk
/// / 4` code rows of 64 bytes; `col0 + 32 ≤ TC` (`+ 16`
/// without `odd`).
#[inline(always)]
unsafe fn pair_dots(
    config: &TileConfig,
    a: *const u8,
    even: Panel,
    odd: Option<Panel>,
    lower: bool,
    out: &mut TileBuf,
    col0: usize,
) {
    let out_hi = out[0].as_mut_ptr().wrapping_add(col0);
    let out_lo = out[NB].as_mut_ptr().wrapping_add(col0);
    let panel_step = config.chunk * NB;
    // SAFETY: (the caller's shapes) the loads read chunk `c` of each
    // panel's code rows (rows 16c ..); the stores write 16 and 8 rows of 64 bytes at
    // columns col0 and col0 + 16 of the buffer's rows 0 and 16.
    unsafe {
        asm!("tilezero tmm0", options(nostack));
        if lower {
            asm!("tilezero tmm1", options(nostack));
        }
        if odd.is_some() {
            asm!("tilezero tmm2", options(nostack));
            if lower {
                asm!("tilezero tmm3", options(nostack));
            }
        }
        for c in 0..config.chunks {
            if config.chunks > 1 {
                load_rows(config, a, c, lower);
            }
            tileload!("6", even.codes.add(c * panel_step), NB * GROUP);
            asm!("tdpbssd tmm0, tmm4, tmm6", options(nostack));
            if lower {
                asm!("tdpbssd tmm1, tmm5, tmm6", options(nostack));
            }
            if let Some(odd) = odd {
                tileload!("7", odd.codes.add(c * panel_step), NB * GROUP);
                asm!("tdpbssd tmm2, tmm4, tmm7", options(nostack));
                if lower {
                    asm!("tdpbssd tmm3, tmm5, tmm7", options(nostack));
                }
            }
        }
        tilestore!("0", out_hi);
        if lower {
            tilestore!("1", out_lo);
        }
        if odd.is_some() {
            tilestore!("2", out_hi.add(NB));
            if lower {
                tilestore!("3", out_lo.add(NB));
            }
        }
    }
}

/// The AMX tiles for [`super::pass_core`]; the tiles must be configured by
/// `config` on the calling thread for as long as it fills.
pub(crate) struct AmxTiles<'a> {
    /// The unsigned side and its rows, signed ([`by_row`]).
    pub(crate) a: &'a Panels,
    pub(crate) a_rows: &'a [u8],
    pub(crate) b: &'a Panels,
    pub(crate) config: &'a Loaded<'a>,
}

impl Tiles for AmxTiles<'_> {
    #[inline(always)]
    fn rows(&self) -> usize {
        self.a.rows
    }

    #[inline(always)]
    fn panels(&self) -> usize {
        self.b.panels
    }

    #[inline(always)]
    fn fill(&mut self, r0: usize, live: usize, p0: usize, np: usize, buf: &mut TileBuf) {
        let (a, b, config) = (self.a, self.b, self.config.config);
        let k = a.groups * GROUP;
        let panel_len = b.groups * NB * GROUP;
        assert!(
            self.a_rows.len() >= (r0 + TR) * k
                && b.data.len() >= (p0 + np) * panel_len
                && np * NB <= TC
                && live <= TR
                && config.chunk * config.chunks == k
                && b.groups == a.groups,
            "AMX tile shapes"
        );
        let panel = |p: usize| Panel {
            // In bounds: p < p0 + np (checked above).
            codes: b.data[p * panel_len..].as_ptr(),
        };
        let rows = self.a_rows[r0 * k..].as_ptr();
        let lower = live > NB;
        // SAFETY: the tiles are configured by `config` for rows of `k`
        // bytes (checked above) as long as `self.config` lives; rows r0 ..
        // r0 + TR of `a_rows`, panels p0 .. p0 + np and their starts exist
        // (checked above), and np · NB ≤ TC.
        unsafe {
            if config.chunks == 1 {
                load_rows(config, rows, 0, lower);
            }
            for q in (0..np).step_by(2) {
                let odd = (q + 1 < np).then(|| panel(p0 + q + 1));
                pair_dots(config, rows, panel(p0 + q), odd, lower, buf, q * NB);
            }
        }
        // SAFETY: `AmxTiles` is only built where AMX is usable, which
        // requires AVX-512F (`super::avx512_vnni`).
        unsafe { finish(a, b, r0, live, p0, np, buf) };
    }
}

/// Turns the integers `D` in `buf` (rows `0 .. live`, panels `0 .. np`) into the
/// VNNI pass's approximate squared distances, in place: the same f32 steps
/// in the same order.
#[target_feature(enable = "avx512f")]
fn finish(a: &Panels, b: &Panels, r0: usize, live: usize, p0: usize, np: usize, buf: &mut TileBuf) {
    use std::arch::x86_64::*;
    let cols = p0 * NB..(p0 + np) * NB;
    let (scale, nb) = (&b.scale[cols.clone()], &b.norm_sq[cols]);
    let rows = r0..r0 + live;
    let (steps, na) = (&a.step[rows.clone()], &a.norm_sq[rows]);
    for q in 0..np {
        let at = q * NB;
        // SAFETY: `scale` and `nb` hold np · NB values, and every row of
        // `buf` TC ≥ np · NB.
        unsafe {
            let sv = _mm512_loadu_ps(scale.as_ptr().add(at));
            let nv = _mm512_loadu_ps(nb.as_ptr().add(at));
            for (row, (&h, &n)) in buf.iter_mut().zip(steps.iter().zip(na)) {
                let o = row.as_mut_ptr().add(at);
                let dot = _mm512_loadu_si512(o.cast());
                let t = _mm512_mul_ps(_mm512_cvtepi32_ps(dot), sv);
                let d = _mm512_add_ps(_mm512_fmadd_ps(t, _mm512_set1_ps(h), nv), _mm512_set1_ps(n));
                _mm512_storeu_ps(o, d);
            }
        }
    }
}
