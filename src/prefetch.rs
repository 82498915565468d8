//! Cache prefetch hints, the one place the crate issues them: safe for any
//! index, since a prefetch reads nothing into the program and never faults.

/// Asks the CPU to bring `data[index]` into the cache (x86-64; elsewhere a
/// no-op). A hint only: it changes no result, and an `index` out of bounds
/// only prefetches some other address.
#[inline(always)]
pub fn prefetch<T>(data: &[T], index: usize) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        // Wrapping: the address need not be in bounds, so it is never
        // dereferenced or offset as if it were.
        let at = data.as_ptr().wrapping_add(index);
        // SAFETY: PREFETCHT0 never faults and writes nothing: any address,
        // mapped or not, is sound.
        #[allow(unsafe_code)]
        unsafe {
            _mm_prefetch::<_MM_HINT_T0>(at.cast::<i8>());
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (data, index);
}
