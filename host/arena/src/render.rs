pub const FRAME_SIZE: u32 = 224;
#[derive(Debug)]
pub struct RgbImage;
