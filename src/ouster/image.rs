//! A scan image's pixel buffer: a `Vec`-like owned slice whose first pixel starts a cache
//! line.
//!
//! The decoder writes a packet's pixels as one run of 16 columns into each row of every
//! image: 64 bytes of a 32-bit image, 32 of a 16-bit one. A row is 4 or 8 KiB wide, so when
//! the image starts on a 64-byte boundary every such run lies within one cache line; from a
//! plain `Vec` (the allocator's 16-byte alignment; large blocks start 16 bytes into a page)
//! every 64-byte run and half the 32-byte ones straddled two lines, each store a split one.
//! Measured in the decode bench, same binary and window, images 64-byte aligned against
//! where `Vec` put them: all-channel DUAL decode ~15% faster (README, Performance).
//!
//! [`Image`] derefs to `[T]`, so reading and writing it is slice code; `to_vec` gives a
//! `Vec` where one is needed.

use std::fmt;
use std::marker::PhantomData;
use std::ops::{Deref, DerefMut};

/// The alignment of an image's first pixel: a cache line.
const ALIGN: usize = 64;

/// What an image may hold: plain integers, for which any bytes (zeros included) are a value.
pub trait Pixel: Copy + Default + PartialEq + fmt::Debug + sealed::Sealed + 'static {}
impl Pixel for u16 {}
impl Pixel for u32 {}

mod sealed {
    pub trait Sealed {}
    impl Sealed for u16 {}
    impl Sealed for u32 {}
}

/// A scan image: `len` pixels, zero when made, 64-byte aligned (see the module docs).
///
/// The pixels live in a zeroed byte buffer (`vec![0u8; n]`: calloc, which for a large
/// fresh block writes nothing, the kernel's pages being zero), from its first 64-byte
/// boundary on.
pub struct Image<T: Pixel> {
    bytes: Vec<u8>,
    /// Where the pixels start in `bytes`: the first 64-byte aligned address.
    offset: usize,
    len: usize,
    _pixel: PhantomData<T>,
}

impl<T: Pixel> Image<T> {
    /// `len` zero pixels.
    pub fn zeroed(len: usize) -> Self {
        let size = len
            .checked_mul(size_of::<T>())
            .and_then(|b| b.checked_add(ALIGN - 1))
            .expect("image size overflows usize");
        let bytes = vec![0u8; size];
        let offset = (ALIGN - bytes.as_ptr() as usize % ALIGN) % ALIGN;
        Image {
            bytes,
            offset,
            len,
            _pixel: PhantomData,
        }
    }
}

impl<T: Pixel> Image<T> {
    /// Has the kernel back the image with memory now (`madvise(MADV_POPULATE_WRITE)`), so
    /// that the first frames decoded into it do not stop on a page fault per 4 KiB first
    /// written (~1,300 per pair of all-channel single-return scans at 2048 x 128): one call
    /// instead of an exception per page, at construction, off the packet path. Contents are
    /// unchanged (zero). Small images (from the heap, their pages already mapped) are left
    /// alone; where the kernel refuses the advice (before 5.14) pages are faulted in on first
    /// write as before.
    pub fn prefault(&mut self) {
        const SMALL: usize = 64 << 10;
        let bytes = self.len * size_of::<T>();
        if bytes < SMALL {
            return;
        }
        let Some(page) = crate::pages::size() else {
            return;
        };
        let start = self.bytes.as_ptr() as usize + self.offset;
        let from = start.next_multiple_of(page);
        let to = (start + bytes) & !(page - 1);
        if to > from {
            // SAFETY: `from..to` is whole pages inside this image's buffer, owned by `self`;
            // populating keeps their contents and touches nothing outside them.
            unsafe {
                libc::madvise(
                    from as *mut libc::c_void,
                    to - from,
                    libc::MADV_POPULATE_WRITE,
                )
            };
        }
    }
}

impl<T: Pixel> Clone for Image<T> {
    /// A new buffer (its alignment offset may differ), with the same pixels.
    fn clone(&self) -> Self {
        Self::from(&**self)
    }
}

impl<T: Pixel> Default for Image<T> {
    /// No pixels (a channel the profile does not have).
    fn default() -> Self {
        Self::zeroed(0)
    }
}

impl<T: Pixel> Deref for Image<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        // SAFETY: `bytes` holds `offset + len * size_of::<T>()` or more initialised bytes
        // (`zeroed` sizes it with 63 to spare, `offset` is below 64, and nothing
        // resizes it); `offset` makes the pointer 64-byte aligned, more than `T`
        // needs; `T` is u16 or u32 (sealed), for which every bit pattern is a value. The
        // buffer is never empty (63 spare bytes), so the pointer is into it.
        unsafe { std::slice::from_raw_parts(self.bytes.as_ptr().add(self.offset).cast(), self.len) }
    }
}

impl<T: Pixel> DerefMut for Image<T> {
    fn deref_mut(&mut self) -> &mut [T] {
        // SAFETY: as in `deref`; `&mut self` makes the borrow unique, and any `T` written is
        // valid bytes.
        unsafe {
            std::slice::from_raw_parts_mut(
                self.bytes.as_mut_ptr().add(self.offset).cast(),
                self.len,
            )
        }
    }
}

impl<T: Pixel> fmt::Debug for Image<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(&**self, f)
    }
}

impl<T: Pixel> PartialEq for Image<T> {
    fn eq(&self, other: &Self) -> bool {
        **self == **other
    }
}

impl<T: Pixel> Eq for Image<T> where T: Eq {}

impl<T: Pixel> PartialEq<[T]> for Image<T> {
    fn eq(&self, other: &[T]) -> bool {
        **self == *other
    }
}

impl<T: Pixel> PartialEq<Vec<T>> for Image<T> {
    fn eq(&self, other: &Vec<T>) -> bool {
        **self == **other
    }
}

impl<T: Pixel> PartialEq<Image<T>> for Vec<T> {
    fn eq(&self, other: &Image<T>) -> bool {
        **self == **other
    }
}

impl<T: Pixel> From<&[T]> for Image<T> {
    fn from(pixels: &[T]) -> Self {
        let mut img = Self::zeroed(pixels.len());
        img.copy_from_slice(pixels);
        img
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn images_are_zeroed_line_aligned_slices() {
        for len in [0, 1, 15, 16, 17, 1000, 2048 * 128] {
            let mut a = Image::<u32>::zeroed(len);
            let mut b = Image::<u16>::zeroed(len);
            assert_eq!((a.len(), b.len()), (len, len));
            assert!(a.iter().all(|&v| v == 0) && b.iter().all(|&v| v == 0));
            assert_eq!(a.as_ptr() as usize % 64, 0);
            assert_eq!(b.as_ptr() as usize % 64, 0);
            for (i, v) in a.iter_mut().enumerate() {
                *v = i as u32 * 7;
            }
            for (i, v) in b.iter_mut().enumerate() {
                *v = i as u16;
            }
            let c = a.clone();
            assert_eq!(c, a);
            assert_eq!(
                c.to_vec(),
                (0..len as u32).map(|i| i * 7).collect::<Vec<_>>()
            );
            assert!(b.iter().enumerate().all(|(i, &v)| v == i as u16));
            assert_eq!(Image::from(&c[..]), a);
            assert_eq!(c.to_vec(), c);
            a.prefault();
            assert_eq!(a, c, "prefaulting keeps the pixels");
        }
    }
}
