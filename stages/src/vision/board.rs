//! Boards, named as OpenCV names chessboards: by inner corners (`4x5`), with the square size.
//! `charuco:4x6` is a ChArUco board with the same inner corners (5 × 7 squares), its white
//! squares holding ArUco markers (see [`crate::vision::charuco`]), so that part of it is enough.

use std::fmt;

/// Markers in the ChArUco dictionary (DICT_4X4_50, [`crate::vision::charuco`]): a ChArUco
/// board may have at most this many white squares.
pub const MARKERS: u32 = 50;

/// A board's size as it is written: `CxR` inner corners, or `charuco:CxR`; checked to be a
/// board there can be, whatever its squares.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(try_from = "String", into = "String")]
pub struct BoardSize {
    pub cols: u32,
    pub rows: u32,
    pub charuco: bool,
}

impl std::str::FromStr for BoardSize {
    type Err = String;

    fn from_str(text: &str) -> Result<BoardSize, String> {
        let bad = || {
            format!(
                "board `{text}`: expected COLSxROWS inner corners, such as 4x5 (or charuco:4x6 for a ChArUco board)"
            )
        };
        let (charuco, dims) = match text.strip_prefix("charuco:") {
            Some(rest) => (true, rest),
            None => (false, text),
        };
        let (c, r) = dims.split_once(['x', 'X']).ok_or_else(bad)?;
        let cols: u32 = c.trim().parse().map_err(|_| bad())?;
        let rows: u32 = r.trim().parse().map_err(|_| bad())?;
        if cols < 2 || rows < 2 || (cols * rows) as usize > crate::messages::MAX_CORNERS {
            return Err(format!(
                "board `{text}`: needs at least 2x2 and at most {} inner corners",
                crate::messages::MAX_CORNERS
            ));
        }
        // Squares are one more than inner corners on each side.
        if charuco && ((cols + 1) * (rows + 1)).div_ceil(2) > MARKERS {
            return Err(format!(
                "board `{text}`: a ChArUco board of {} x {} squares needs more than the dictionary's {} markers",
                cols + 1,
                rows + 1,
                MARKERS
            ));
        }
        Ok(BoardSize { cols, rows, charuco })
    }
}

impl fmt::Display for BoardSize {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let kind = if self.charuco { "charuco:" } else { "" };
        write!(f, "{kind}{}x{}", self.cols, self.rows)
    }
}

impl TryFrom<String> for BoardSize {
    type Error = String;

    fn try_from(text: String) -> Result<BoardSize, String> {
        text.parse()
    }
}

impl From<BoardSize> for String {
    fn from(size: BoardSize) -> String {
        size.to_string()
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Board {
    /// Inner corners along a row (x).
    pub cols: u32,
    /// Inner corners along a column (y).
    pub rows: u32,
    pub square_m: f64,
    /// A ChArUco board rather than a plain chessboard.
    pub charuco: bool,
}

impl fmt::Display for Board {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let kind = if self.charuco { "ChArUco board, " } else { "" };
        write!(f, "{kind}{}x{} inner corners, {} m squares", self.cols, self.rows, self.square_m)
    }
}

impl Board {
    /// Parses `CxR` (inner corners) and checks that the board has one orientation only.
    /// `allow_symmetric` lets a rotation-symmetric board through (OpenCV's common 9x6 one)
    /// for users who accept that its pose may turn by 180° from one view to the next.
    pub fn parse(size: &str, square_m: f64, allow_symmetric: bool) -> Result<Board, String> {
        Board::new(size.parse()?, square_m, allow_symmetric)
    }

    /// The board of `size` with squares of `square_m`, if it has one orientation only (or
    /// `allow_symmetric`).
    pub fn new(size: BoardSize, square_m: f64, allow_symmetric: bool) -> Result<Board, String> {
        if !(square_m.is_finite() && square_m > 0.0) {
            return Err(format!("square size {square_m}: expected a positive length in metres"));
        }
        let BoardSize { cols, rows, charuco } = size;
        let board = Board { cols, rows, square_m, charuco };
        // A ChArUco board's markers tell its orientation, whatever its shape.
        if !allow_symmetric && !charuco && board.symmetric() {
            return Err(format!(
                "board `{size}` ({} x {} squares) is rotation-symmetric: a pose on it is ambiguous by 180°; use a board with an odd number of squares on one side and an even number on the other (such as 4x5 inner corners), or allow it knowingly (allow_symmetric = true, --allow-symmetric)",
                cols + 1,
                rows + 1
            ));
        }
        Ok(board)
    }

    /// Its size as it is written.
    pub fn size(&self) -> BoardSize {
        BoardSize { cols: self.cols, rows: self.rows, charuco: self.charuco }
    }

    /// True if the board looks the same turned by 180°: squares on both sides both even or
    /// both odd (squares are one more than inner corners).
    pub fn symmetric(&self) -> bool {
        (self.cols + 1) % 2 == (self.rows + 1) % 2
    }

    pub fn corners(&self) -> usize {
        (self.cols * self.rows) as usize
    }

    /// Corner `k` in board coordinates (m), in OpenCV's order: row by row, x along a row.
    pub fn object_point(&self, k: usize) -> [f64; 3] {
        let (i, j) = (k % self.cols as usize, k / self.cols as usize);
        [i as f64 * self.square_m, j as f64 * self.square_m, 0.0]
    }

    /// The board's centre (m), in board coordinates.
    pub fn centre(&self) -> [f64; 3] {
        [(self.cols - 1) as f64 * self.square_m / 2.0, (self.rows - 1) as f64 * self.square_m / 2.0, 0.0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_inner_corners_and_refuses_symmetric_boards() {
        let b = Board::parse("4x5", 0.05, false).unwrap();
        assert_eq!((b.cols, b.rows, b.corners()), (4, 5, 20));
        assert_eq!(b.object_point(5), [0.05, 0.05, 0.0]);
        let err = Board::parse("5x5", 0.05, false).unwrap_err();
        assert!(err.contains("rotation-symmetric"), "{err}");
        assert!(Board::parse("9x6", 0.025, false).is_ok(), "10 x 7 squares has one orientation");
        assert!(Board::parse("4x4", 0.025, false).is_err(), "5 x 5 squares is symmetric");
        assert!(Board::parse("4x4", 0.025, true).is_ok());
        assert!(Board::parse("4by5", 0.05, false).is_err());
        assert!(Board::parse("4x5", -1.0, false).is_err());
    }

    /// A size reads as it is written and writes back the same; what no board can be is
    /// refused by the text alone, whatever its squares, and a size that reads keeps its
    /// shape in the board made of it.
    #[test]
    fn a_size_is_its_text_and_the_board_keeps_it() {
        for text in ["4x5", "charuco:4x6", "9x6"] {
            let size: BoardSize = text.parse().unwrap();
            assert_eq!(size.to_string(), text);
            assert_eq!(Board::new(size, 0.05, true).unwrap().size(), size);
        }
        assert_eq!("4X5".parse::<BoardSize>().unwrap(), BoardSize { cols: 4, rows: 5, charuco: false });
        for bad in ["4by5", "1x5", "x5", "charuco:9x10", "30x30", ""] {
            assert!(bad.parse::<BoardSize>().is_err(), "{bad}");
        }
        let err = Board::new("5x5".parse().unwrap(), 0.05, false).unwrap_err();
        assert!(err.starts_with("board `5x5` (6 x 6 squares) is rotation-symmetric"), "{err}");
    }
}
