//! The ports of a stage kind, typed by the message they carry: two ports connect only if they
//! carry the same Rust type, and a stage cannot send or read another.

use std::marker::PhantomData;

/// A message type that crosses between stages: a `#[repr(C)]` plain-data type, read in place
/// by the receiver. Its Rust type is its identity: two ports connect only if they carry the
/// same type, whatever its name or size.
pub trait Message: bytemuck::Pod {
    /// The name graph errors and the schema use.
    const NAME: &'static str;
    /// A variable-size message is this type followed by bytes of a size the stage states when
    /// it is built (a frame: its header, then its pixels); a fixed-size one is the type alone.
    const VARIABLE: bool = false;
    /// How the message crosses to another host, if it does not go as its bytes (a frame goes
    /// JPEG-compressed); a variable-size type without one cannot cross.
    fn link_codec() -> Option<Box<dyn crate::transport::codec::Codec>> {
        None
    }
}

/// The type of the messages on a port, as validation and the transports see it.
#[derive(Debug, Clone, Copy)]
pub struct MsgType {
    pub name: &'static str,
    /// `Some(n)`: every message is exactly `n` bytes (a fixed-size `#[repr(C)]` type).
    /// `None`: variable size up to a capacity the stage states when it is built (frames).
    pub fixed_size: Option<usize>,
    /// See [`Message::link_codec`].
    pub codec: fn() -> Option<Box<dyn crate::transport::codec::Codec>>,
    id: fn() -> std::any::TypeId,
}

impl MsgType {
    pub const fn of<M: Message>() -> MsgType {
        MsgType {
            name: M::NAME,
            fixed_size: if M::VARIABLE { None } else { Some(std::mem::size_of::<M>()) },
            codec: M::link_codec,
            id: std::any::TypeId::of::<M>,
        }
    }
}

impl PartialEq for MsgType {
    fn eq(&self, other: &Self) -> bool {
        (self.id)() == (other.id)()
    }
}

impl Eq for MsgType {}

#[derive(Debug, Clone, Copy)]
pub struct PortSpec {
    pub name: &'static str,
    pub msg: MsgType,
    /// An input that must never hold back its producer (a viewer's): its queue is `latest`
    /// unless the graph asks for `ring`, and a graph that asks for `all` is refused.
    pub viewer: bool,
}

/// An input port of a kind, typed by its message: [`crate::stage::Input::read`] on it gives
/// an `&M`, so a stage cannot read another type from it. Declared as a constant of the kind,
/// its index the port's place in [`crate::stage::spec::StageKind::INPUTS`].
pub struct In<M: Message> {
    pub index: usize,
    pub name: &'static str,
    _message: PhantomData<fn() -> M>,
}

/// An output port of a kind, typed by its message: sending another type on it does not compile.
///
/// ```
/// # use posewatch_engine::error::StageError;
/// # use posewatch_engine::stage::ports::{Message, Out};
/// # use posewatch_engine::stage::Outputs;
/// # #[repr(C)] #[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)] struct Pose(f64);
/// # impl Message for Pose { const NAME: &'static str = "pose"; }
/// const POSES: Out<Pose> = Out::new(0, "poses");
/// fn send(out: &mut Outputs, pose: &Pose) -> Result<(), StageError> {
///     out.send(POSES, pose)
/// }
/// ```
/// ```compile_fail
/// # use posewatch_engine::error::StageError;
/// # use posewatch_engine::stage::ports::{Message, Out};
/// # use posewatch_engine::stage::Outputs;
/// # #[repr(C)] #[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)] struct Pose(f64);
/// # impl Message for Pose { const NAME: &'static str = "pose"; }
/// # #[repr(C)] #[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)] struct Corners(f64);
/// # impl Message for Corners { const NAME: &'static str = "corners"; }
/// const CORNERS: Out<Corners> = Out::new(0, "corners");
/// fn send(out: &mut Outputs, pose: &Pose) -> Result<(), StageError> {
///     out.send(CORNERS, pose) // a Pose on a Corners port
/// }
/// ```
pub struct Out<M: Message> {
    pub index: usize,
    pub name: &'static str,
    _message: PhantomData<fn() -> M>,
}

macro_rules! port {
    ($port:ident) => {
        impl<M: Message> $port<M> {
            pub const fn new(index: usize, name: &'static str) -> Self {
                $port { index, name, _message: PhantomData }
            }

            /// The port as the kind's declaration lists it.
            pub const fn spec(&self) -> PortSpec {
                PortSpec { name: self.name, msg: MsgType::of::<M>(), viewer: false }
            }
        }

        impl<M: Message> Clone for $port<M> {
            fn clone(&self) -> Self {
                *self
            }
        }

        impl<M: Message> Copy for $port<M> {}
    };
}

port!(In);
port!(Out);

impl<M: Message> In<M> {
    /// The port as a viewer declares it: see [`PortSpec::viewer`].
    pub const fn viewer_spec(&self) -> PortSpec {
        PortSpec { viewer: true, ..self.spec() }
    }
}
