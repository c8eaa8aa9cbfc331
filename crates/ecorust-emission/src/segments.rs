//! Chunked columns read in place: a frame's columns arrive as Arrow chunks (a polars frame
//! built by `concat` or read from Parquet row groups has many), not always cut at the same
//! rows. Joining them would copy every column into fresh memory; instead the rows are split
//! at every chunk boundary of any column into segments in which each column is one slice.

use std::ops::Range;

/// The segment boundaries of columns with chunk lengths `lengths[column]`: the sorted union of
/// their chunk ends, as row ranges. `None` when the columns differ in total length (the
/// total of each is returned for the message).
pub fn boundaries(lengths: &[Vec<usize>]) -> Result<Vec<Range<usize>>, Vec<usize>> {
    let totals: Vec<usize> = lengths.iter().map(|chunks| chunks.iter().sum()).collect();
    if totals.windows(2).any(|pair| pair[0] != pair[1]) {
        return Err(totals);
    }
    let mut ends: Vec<usize> = lengths
        .iter()
        .flat_map(|chunks| {
            chunks.iter().scan(0, |end, &length| {
                *end += length;
                Some(*end)
            })
        })
        .filter(|&end| end > 0)
        .collect();
    ends.sort_unstable();
    ends.dedup();
    let mut start = 0;
    Ok(ends
        .into_iter()
        .map(|end| {
            let range = start..end;
            start = end;
            range
        })
        .collect())
}

/// The rows `segments` of a column given as `chunks`, one slice per segment (each segment lies
/// in one chunk: the segments come from [`boundaries`] over this column's chunks, among others).
pub fn cut<'a, T>(chunks: &[&'a [T]], segments: &[Range<usize>]) -> Vec<&'a [T]> {
    let mut slices = Vec::with_capacity(segments.len());
    let mut chunk = 0;
    let mut chunk_start = 0;
    for segment in segments {
        while chunk < chunks.len() && chunk_start + chunks[chunk].len() <= segment.start {
            chunk_start += chunks[chunk].len();
            chunk += 1;
        }
        let slice = chunks
            .get(chunk)
            .and_then(|values| values.get(segment.start - chunk_start..segment.end - chunk_start))
            .unwrap_or(&[]);
        slices.push(slice);
    }
    slices
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_cut_every_column_at_every_boundary() -> Result<(), Vec<usize>> {
        let a: Vec<i32> = (0..10).collect();
        let b: Vec<i32> = (100..110).collect();
        let a_chunks: Vec<&[i32]> = vec![&a[..4], &a[4..]];
        let b_chunks: Vec<&[i32]> = vec![&b[..2], &b[2..7], &b[7..]];
        let segments = boundaries(&[vec![4, 6], vec![2, 5, 3]])?;
        assert_eq!(segments, vec![0..2, 2..4, 4..7, 7..10]);
        let a_cut = cut(&a_chunks, &segments);
        let b_cut = cut(&b_chunks, &segments);
        for (segment, (x, y)) in segments.iter().zip(a_cut.iter().zip(&b_cut)) {
            assert_eq!(*x, &a[segment.clone()]);
            assert_eq!(*y, &b[segment.clone()]);
        }
        assert_eq!(boundaries(&[vec![4], vec![5]]), Err(vec![4, 5]));
        assert_eq!(boundaries(&[vec![0], vec![]]), Ok(vec![]));
        Ok(())
    }
}
