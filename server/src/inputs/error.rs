//! Why a request's input gives no encoder inputs.

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InputError {
    /// A field of the request (a dotted path such as `scene.map.lanes[0]`) holds what cannot be
    /// turned into inputs.
    #[error("{field}: {message}")]
    Invalid { field: String, message: String },
    /// The model's inputs and the sensor model disagree: the server's fault, not the request's.
    #[error("{0}")]
    Model(String),
}

impl InputError {
    pub fn invalid(field: impl Into<String>, message: impl Into<String>) -> InputError {
        InputError::Invalid {
            field: field.into(),
            message: message.into(),
        }
    }

    /// The request field at fault, where the request is.
    pub fn field(&self) -> Option<&str> {
        match self {
            InputError::Invalid { field, .. } => Some(field),
            InputError::Model(_) => None,
        }
    }
}
