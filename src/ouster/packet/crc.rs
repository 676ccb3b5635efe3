//! CRC-64/XZ (ECMA-182 polynomial, reflected, init and xorout all ones), the checksum Ouster
//! firmware 3.x writes into the last 8 bytes of each lidar packet's footer.
//!
//! Checking runs at well over 100x the sensor's line rate, so [`crc64_xz`] uses the carry-less
//! multiply folding of the `crc-fast` crate, chosen at run time: AVX-512 VPCLMULQDQ (four
//! 128-bit folds per instruction) where the CPU has it, else PCLMULQDQ / PMULL, else tables.
//! On the decode bench's Sapphire Rapids core a 24.8 kB RNG19 packet (in L1) takes 0.30 us,
//! against 0.94 us with `crc64fast` (PCLMULQDQ only), the crate used before. The
//! slicing-by-8 implementation below is the reference it is tested against.

const POLY_REFLECTED: u64 = 0xC96C_5795_D787_0F42;

const fn make_tables() -> [[u64; 256]; 8] {
    let mut t = [[0u64; 256]; 8];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u64;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 {
                (c >> 1) ^ POLY_REFLECTED
            } else {
                c >> 1
            };
            k += 1;
        }
        t[0][i] = c;
        i += 1;
    }
    let mut s = 1;
    while s < 8 {
        let mut i = 0;
        while i < 256 {
            let prev = t[s - 1][i];
            t[s][i] = (prev >> 8) ^ t[0][(prev & 0xff) as usize];
            i += 1;
        }
        s += 1;
    }
    t
}

static TABLES: [[u64; 256]; 8] = make_tables();

/// CRC-64/XZ of `data`.
pub fn crc64_xz(data: &[u8]) -> u64 {
    crc_fast::checksum(crc_fast::CrcAlgorithm::Crc64Xz, data)
}

/// CRC-64/XZ by slicing-by-8 tables (the reference for the SIMD path).
pub fn crc64_xz_tables(data: &[u8]) -> u64 {
    let t = &TABLES;
    let mut crc = !0u64;
    let mut chunks = data.chunks_exact(8);
    for c in &mut chunks {
        let mut w = [0u8; 8];
        w.copy_from_slice(c);
        let v = crc ^ u64::from_le_bytes(w);
        crc = t[7][(v & 0xff) as usize]
            ^ t[6][((v >> 8) & 0xff) as usize]
            ^ t[5][((v >> 16) & 0xff) as usize]
            ^ t[4][((v >> 24) & 0xff) as usize]
            ^ t[3][((v >> 32) & 0xff) as usize]
            ^ t[2][((v >> 40) & 0xff) as usize]
            ^ t[1][((v >> 48) & 0xff) as usize]
            ^ t[0][(v >> 56) as usize];
    }
    for &b in chunks.remainder() {
        crc = (crc >> 8) ^ t[0][((crc ^ b as u64) & 0xff) as usize];
    }
    !crc
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn standard_check_value() {
        // The catalogue check value of CRC-64/XZ.
        assert_eq!(crc64_xz(b"123456789"), 0x995D_C9BB_DF19_39FA);
        assert_eq!(crc64_xz(b""), 0);
    }

    #[test]
    fn simd_and_table_implementations_agree() {
        let data: Vec<u8> = (0..30_000u32)
            .map(|i| (i.wrapping_mul(2654435761) >> 13) as u8)
            .collect();
        for n in [
            0, 1, 7, 8, 9, 15, 16, 63, 64, 127, 128, 129, 1000, 8448, 24832, 30_000,
        ] {
            assert_eq!(
                crc64_xz(&data[..n]),
                crc64_xz_tables(&data[..n]),
                "length {n}"
            );
        }
    }

    #[test]
    fn sliced_and_bytewise_agree_on_every_length() {
        let data: Vec<u8> = (0..100u32).map(|i| (i * 37 + 11) as u8).collect();
        for n in 0..data.len() {
            let mut crc = !0u64;
            for &b in &data[..n] {
                crc = (crc >> 8) ^ TABLES[0][((crc ^ b as u64) & 0xff) as usize];
            }
            assert_eq!(crc64_xz_tables(&data[..n]), !crc, "length {n}");
        }
    }
}
