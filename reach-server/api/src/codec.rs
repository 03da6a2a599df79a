//! The gRPC codec of `rlgp.reach.v1.Reachability`: prost's, except for what a message that does
//! not decode is reported as.
//!
//! tonic-prost reports every undecodable message as INTERNAL (the gRPC status-code table's
//! choice for a parse failure). A request that does not decode is the caller's mistake, so
//! the server answers INVALID_ARGUMENT; a response that does not decode (on the client side)
//! stays INTERNAL. The generated server and client use [`ReachCodec`] (`codec_path` in
//! `build.rs`); encoding is prost's, unchanged. `tests/grpc.rs` sends undecodable bytes over
//! the wire (tonic does not let a `DecodeBuf` be made outside it).

use std::marker::PhantomData;

use tonic::Status;
use tonic::codec::{BufferSettings, Codec, DecodeBuf, Decoder};
use tonic_prost::{ProstCodec, ProstDecoder, ProstEncoder};

use crate::proto;

/// A message the codec decodes: what it is called in errors and the status code of a copy of it
/// that does not decode. Implemented for every top-level request and response of the service
/// (a new RPC does not build until its messages say which side they come from).
pub trait Received {
    /// The message's proto name, as errors print it.
    const NAME: &'static str;
    /// The code when it does not decode: INVALID_ARGUMENT for requests, INTERNAL for
    /// responses.
    const UNDECODABLE: tonic::Code;
}

macro_rules! received {
    ($code:ident: $($message:ident),+ $(,)?) => {$(
        impl Received for proto::$message {
            const NAME: &'static str = concat!("rlgp.reach.v1.", stringify!($message));
            const UNDECODABLE: tonic::Code = tonic::Code::$code;
        }
    )+};
}

received!(InvalidArgument:
    GetWorkspaceRequest,
    BuildGraphRequest,
    QueryPathRequest,
    QueryHeuristicRequest,
    GetGraphRequest,
    GetStatsRequest,
);
received!(Internal: Workspace, BuildProgress, QueryPathResponse, QueryHeuristicResponse, Graph, Stats);

/// prost's codec with [`ReachDecoder`] (see the module documentation).
#[derive(Debug, Clone)]
pub struct ReachCodec<T, U> {
    _messages: PhantomData<(T, U)>,
}

impl<T, U> Default for ReachCodec<T, U> {
    fn default() -> Self {
        ReachCodec {
            _messages: PhantomData,
        }
    }
}

impl<T, U> Codec for ReachCodec<T, U>
where
    T: prost::Message + Send + 'static,
    U: prost::Message + Default + Received + Send + 'static,
{
    type Encode = T;
    type Decode = U;
    type Encoder = ProstEncoder<T>;
    type Decoder = ReachDecoder<U>;

    fn encoder(&mut self) -> Self::Encoder {
        ProstEncoder::new(BufferSettings::default())
    }

    fn decoder(&mut self) -> Self::Decoder {
        ReachDecoder {
            inner: ProstCodec::<T, U>::raw_decoder(BufferSettings::default()),
        }
    }
}

/// prost's decoder; a message that does not decode is [`Received::UNDECODABLE`], naming it.
#[derive(Debug, Clone)]
pub struct ReachDecoder<U> {
    inner: ProstDecoder<U>,
}

impl<U: prost::Message + Default + Received> Decoder for ReachDecoder<U> {
    type Item = U;
    type Error = Status;

    fn decode(&mut self, buf: &mut DecodeBuf<'_>) -> Result<Option<U>, Status> {
        self.inner.decode(buf).map_err(|status| {
            Status::new(
                U::UNDECODABLE,
                format!("{} does not decode: {}", U::NAME, status.message()),
            )
        })
    }

    fn buffer_settings(&self) -> BufferSettings {
        self.inner.buffer_settings()
    }
}
