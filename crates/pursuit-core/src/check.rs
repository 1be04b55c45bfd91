//! Range checks of configuration values, shared by every parameter block: one rule for what
//! "positive" and "non-negative" mean (finite, too), each error type saying it in its own
//! variants ([`RangeError`]).

/// An error type that can report a value out of its range.
pub trait RangeError {
    /// `name = value` is not positive and finite.
    fn not_positive(name: &'static str, value: f64) -> Self;
    /// `name = value` is negative or not finite.
    fn negative(name: &'static str, value: f64) -> Self;
}

/// `value > 0` and finite.
pub fn positive<E: RangeError>(name: &'static str, value: f64) -> Result<(), E> {
    if value > 0.0 && value.is_finite() {
        Ok(())
    } else {
        Err(E::not_positive(name, value))
    }
}

/// `value ≥ 0` and finite.
pub fn non_negative<E: RangeError>(name: &'static str, value: f64) -> Result<(), E> {
    if value >= 0.0 && value.is_finite() {
        Ok(())
    } else {
        Err(E::negative(name, value))
    }
}
