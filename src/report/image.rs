//! An RGB8 image in memory: what the rasteriser and the PNG plots produce, PNG encoding, and
//! side-by-side composition (source and target next to each other, as in the paper's figures).

use super::ReportError;

/// `width × height` RGB pixels, row-major from the top-left, 3 bytes a pixel. Never empty: the
/// constructors reject a zero dimension, so PNG encoding cannot fail on the size.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image {
    width: u32,
    height: u32,
    data: Vec<u8>,
}

impl Image {
    /// An image filled with one colour.
    pub fn filled(width: u32, height: u32, colour: [u8; 3]) -> Result<Self, ReportError> {
        check_size(width, height)?;
        let data = colour.repeat(width as usize * height as usize);
        Ok(Self {
            width,
            height,
            data,
        })
    }

    /// An image from raw row-major RGB bytes.
    pub fn from_raw(width: u32, height: u32, data: Vec<u8>) -> Result<Self, ReportError> {
        check_size(width, height)?;
        let expected = width as usize * height as usize * 3;
        if data.len() != expected {
            return Err(ReportError::ImageData {
                width,
                height,
                expected,
                got: data.len(),
            });
        }
        Ok(Self {
            width,
            height,
            data,
        })
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    /// The raw row-major RGB bytes.
    pub fn as_raw(&self) -> &[u8] {
        &self.data
    }

    pub fn into_raw(self) -> Vec<u8> {
        self.data
    }

    /// The pixel at column `x`, row `y` (row 0 at the top). Panics out of range, like indexing.
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        assert!(
            x < self.width && y < self.height,
            "pixel ({x}, {y}) outside {} x {}",
            self.width,
            self.height
        );
        let i = 3 * (y as usize * self.width as usize + x as usize);
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }

    pub fn set_pixel(&mut self, x: u32, y: u32, colour: [u8; 3]) {
        assert!(
            x < self.width && y < self.height,
            "pixel ({x}, {y}) outside {} x {}",
            self.width,
            self.height
        );
        let i = 3 * (y as usize * self.width as usize + x as usize);
        self.data[i..i + 3].copy_from_slice(&colour);
    }

    /// Every pixel, row by row.
    pub fn pixels(&self) -> impl Iterator<Item = [u8; 3]> + '_ {
        self.data.chunks_exact(3).map(|p| [p[0], p[1], p[2]])
    }

    /// The image as PNG bytes (8-bit RGB), e.g. for a file or a base64 data URI.
    pub fn to_png(&self) -> Vec<u8> {
        let mut out = Vec::new();
        {
            let mut encoder = png::Encoder::new(&mut out, self.width, self.height);
            encoder.set_color(png::ColorType::Rgb);
            encoder.set_depth(png::BitDepth::Eight);
            // Writing into a Vec cannot fail for I/O reasons, and the size and data length are
            // checked on construction, which are the encoder's only other failure modes.
            let mut writer = encoder
                .write_header()
                .expect("PNG header of a checked non-empty RGB image");
            writer
                .write_image_data(&self.data)
                .expect("PNG data of a checked non-empty RGB image");
        }
        out
    }
}

fn check_size(width: u32, height: u32) -> Result<(), ReportError> {
    if width == 0 || height == 0 {
        return Err(ReportError::ImageSize { width, height });
    }
    Ok(())
}

/// `images` left to right, `gap` white pixels apart, each vertically centred on a white canvas
/// as tall as the tallest.
pub fn side_by_side(images: &[Image], gap: u32) -> Result<Image, ReportError> {
    if images.is_empty() {
        return Err(ReportError::NoImages);
    }
    let width = images.iter().map(|i| i.width).sum::<u32>() + gap * (images.len() as u32 - 1);
    let height = images.iter().map(|i| i.height).max().unwrap_or(1);
    let mut out = Image::filled(width, height, [255; 3])?;
    let row_bytes = 3 * width as usize;
    let mut x0 = 0usize;
    for im in images {
        let y0 = ((height - im.height) / 2) as usize;
        let w = 3 * im.width as usize;
        for (y, row) in im.data.chunks_exact(w).enumerate() {
            let at = (y0 + y) * row_bytes + 3 * x0;
            out.data[at..at + w].copy_from_slice(row);
        }
        x0 += (im.width + gap) as usize;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_and_data_are_checked() {
        assert_eq!(
            Image::filled(0, 3, [0; 3]),
            Err(ReportError::ImageSize {
                width: 0,
                height: 3
            })
        );
        assert!(matches!(
            Image::from_raw(2, 2, vec![0; 11]),
            Err(ReportError::ImageData {
                expected: 12,
                got: 11,
                ..
            })
        ));
        assert_eq!(side_by_side(&[], 4), Err(ReportError::NoImages));
    }

    #[test]
    fn png_round_trips() {
        let mut im = Image::filled(5, 3, [10, 20, 30]).unwrap();
        im.set_pixel(4, 2, [200, 100, 0]);
        let bytes = im.to_png();
        let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (5, 3));
        assert_eq!(info.color_type, png::ColorType::Rgb);
        assert_eq!(&buf[..info.buffer_size()], im.as_raw());
    }

    #[test]
    fn side_by_side_places_each_image() {
        let a = Image::filled(2, 4, [255, 0, 0]).unwrap();
        let b = Image::filled(3, 2, [0, 0, 255]).unwrap();
        let s = side_by_side(&[a, b], 1).unwrap();
        assert_eq!((s.width(), s.height()), (6, 4));
        assert_eq!(s.pixel(0, 0), [255, 0, 0]);
        assert_eq!(s.pixel(1, 3), [255, 0, 0]);
        assert_eq!(s.pixel(2, 1), [255, 255, 255], "the gap is white");
        // b is centred vertically: rows 1 and 2, white above and below.
        assert_eq!(s.pixel(3, 0), [255, 255, 255]);
        assert_eq!(s.pixel(3, 1), [0, 0, 255]);
        assert_eq!(s.pixel(5, 2), [0, 0, 255]);
        assert_eq!(s.pixel(5, 3), [255, 255, 255]);
    }
}
