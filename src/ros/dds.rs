//! The ROS 2 transport: a participant (ros2-client over RustDDS: node discovery, parameters,
//! `/rosout`) and readers and writers that carry terramem's own CDR payloads (`log::msg`) as
//! raw bytes, so that every message type has one codec whether it comes from a log or the
//! network.

use super::RosError;
use bytes::Bytes;
use ros2_client::dds::rustdds;
use ros2_client::parameters::ParameterValue;
use ros2_client::{Context, ContextOptions, Node, NodeName, NodeOptions};
use rustdds::no_key::{DataWriter, SimpleDataReader};
use rustdds::policy::{Durability, History, Reliability};
use rustdds::{QosPolicies, QosPolicyBuilder, RepresentationIdentifier, TopicKind};

/// A message as it came off the network: the CDR payload with its 4-byte encapsulation
/// header (as a log stores it), and when it arrived (wall time, ns since the Unix epoch).
#[derive(Debug, Clone)]
pub struct RawSample {
    pub payload: Vec<u8>,
    pub received_ns: i64,
}

/// Passes payloads through untouched: decoding is `log::msg`'s.
pub struct RawCdr;

#[derive(Debug, thiserror::Error)]
#[error("raw CDR payload")]
pub struct RawCdrError;

impl rustdds::no_key::DeserializerAdapter<Vec<u8>> for RawCdr {
    type Error = RawCdrError;
    type Decoded = Vec<u8>;
    fn supported_encodings() -> &'static [RepresentationIdentifier] {
        &[
            RepresentationIdentifier::CDR_LE,
            RepresentationIdentifier::CDR_BE,
        ]
    }
    fn transform_decoded(decoded: Vec<u8>) -> Vec<u8> {
        decoded
    }
}

/// The decoder of [`RawCdr`]: the encapsulation header put back in front of the bytes.
#[derive(Clone, Copy)]
pub struct RawDecoder;

impl<'de> rustdds::no_key::Decode<'de, Vec<u8>> for RawDecoder {
    type Error = RawCdrError;
    fn decode_bytes(
        self,
        input: &'de [u8],
        encoding: RepresentationIdentifier,
    ) -> Result<Vec<u8>, RawCdrError> {
        let mut out = Vec::with_capacity(input.len() + 4);
        out.extend_from_slice(&encoding.to_bytes());
        out.extend_from_slice(&[0, 0]);
        out.extend_from_slice(input);
        Ok(out)
    }
}

impl rustdds::no_key::DefaultDecoder<Vec<u8>> for RawCdr {
    type Decoder = RawDecoder;
    const DECODER: RawDecoder = RawDecoder;
}

impl rustdds::no_key::SerializerAdapter<Vec<u8>> for RawCdr {
    type Error = RawCdrError;
    fn output_encoding() -> RepresentationIdentifier {
        RepresentationIdentifier::CDR_LE
    }
    /// `log::msg`'s payloads are little-endian CDR with their 4-byte header, which DDS
    /// writes itself.
    fn to_bytes(value: &Vec<u8>) -> Result<Bytes, RawCdrError> {
        match value.get(..2) {
            Some([0, 1]) => Ok(Bytes::copy_from_slice(&value[4.min(value.len())..])),
            _ => Err(RawCdrError),
        }
    }
}

/// The DDS type name of a ROS 2 type: `sensor_msgs/msg/Image` → `sensor_msgs::msg::dds_::Image_`.
pub fn dds_type_name(ros_type: &str) -> String {
    let parts: Vec<&str> = ros_type.split('/').collect();
    match parts.as_slice() {
        [pkg, "msg", ty] | [pkg, ty] => format!("{pkg}::msg::dds_::{ty}_"),
        _ => ros_type.to_string(),
    }
}

/// The ROS 2 type name of a DDS type (the inverse of [`dds_type_name`]).
pub fn ros_type_name(dds_type: &str) -> Option<String> {
    let (pkg, rest) = dds_type.split_once("::msg::dds_::")?;
    Some(format!("{pkg}/msg/{}", rest.strip_suffix('_')?))
}

/// A topic's quality of service, in ROS 2's terms.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    pub reliable: bool,
    pub transient_local: bool,
    pub depth: i32,
}

impl Qos {
    /// ROS 2's default for topics: reliable, volatile, keep last 10.
    pub const DEFAULT: Qos = Qos {
        reliable: true,
        transient_local: false,
        depth: 10,
    };
    /// Sensor data (`rclcpp::SensorDataQoS`): best effort, volatile, keep last 5.
    pub const SENSOR: Qos = Qos {
        reliable: false,
        transient_local: false,
        depth: 5,
    };
    /// Latched: reliable, transient local, keep last 1 (maps, `/tf_static`).
    pub const LATCHED: Qos = Qos {
        reliable: true,
        transient_local: true,
        depth: 1,
    };

    fn policies(self) -> QosPolicies {
        QosPolicyBuilder::new()
            .reliability(if self.reliable {
                Reliability::Reliable {
                    max_blocking_time: rustdds::Duration::from_millis(100),
                }
            } else {
                Reliability::BestEffort
            })
            .durability(if self.transient_local {
                Durability::TransientLocal
            } else {
                Durability::Volatile
            })
            .history(History::KeepLast {
                depth: self.depth.max(1),
            })
            .build()
    }

    /// What a reader asks for to hear any writer of the topic: best effort (matches both
    /// reliable and best-effort writers) unless `latched`, which asks for transient local to
    /// get the last sample of writers that keep one.
    pub fn reader(depth: i32, latched: bool) -> Qos {
        Qos {
            reliable: latched,
            transient_local: latched,
            depth,
        }
    }
}

/// One ROS 2 participant with one node.
pub struct Participant {
    context: Context,
    node: Node,
    publisher: rustdds::Publisher,
    subscriber: rustdds::Subscriber,
    domain_id: u16,
    spinner: Option<std::thread::JoinHandle<()>>,
}

/// A reader of raw payloads.
pub struct RawReader {
    pub topic: String,
    pub ros_type: String,
    reader: SimpleDataReader<Vec<u8>, RawCdr>,
}

/// A writer of raw payloads.
pub struct RawWriter {
    pub topic: String,
    writer: DataWriter<Vec<u8>, RawCdr>,
}

fn dds_err(what: &str, e: impl std::fmt::Display) -> RosError {
    RosError::Dds {
        what: what.to_string(),
        why: e.to_string(),
    }
}

/// Wall time now, ns since the Unix epoch.
pub fn wall_ns() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i64)
}

impl Participant {
    /// Joins DDS domain `domain_id` as node `namespace/name`, offering `parameters` through the
    /// ROS 2 parameter services (`ros2 param list` / `get`).
    pub fn new(
        domain_id: u16,
        namespace: &str,
        name: &str,
        parameters: &[(String, ParameterValue)],
    ) -> Result<Self, RosError> {
        let context = Context::with_options(ContextOptions::new().domain_id(domain_id))
            .map_err(|e| dds_err(&format!("joining DDS domain {domain_id}"), e))?;
        let node_name = NodeName::new(namespace, name).map_err(|e| RosError::Args {
            why: format!("node name `{name}` in namespace `{namespace}`: {e:?}"),
        })?;
        let mut options = NodeOptions::new().enable_rosout(true);
        for (k, v) in parameters {
            options = options.declare_parameter(k, v.clone());
        }
        let mut node = context
            .new_node(node_name, options)
            .map_err(|e| dds_err("creating the node", e))?;
        let spinner = node
            .spinner()
            .map_err(|e| dds_err("starting the node's spinner", e))?;
        let spinner = std::thread::Builder::new()
            .name("ros-spinner".into())
            .spawn(move || {
                if let Err(e) = futures::executor::block_on(spinner.spin()) {
                    tracing::warn!("ROS 2 node spinner ended: {e}");
                }
            })
            .map_err(|e| dds_err("starting the node's spinner", e))?;
        let dp = context.domain_participant();
        let publisher = dp
            .create_publisher(&QosPolicies::qos_none())
            .map_err(|e| dds_err("creating a DDS publisher", e))?;
        let subscriber = dp
            .create_subscriber(&QosPolicies::qos_none())
            .map_err(|e| dds_err("creating a DDS subscriber", e))?;
        Ok(Self {
            context,
            node,
            publisher,
            subscriber,
            domain_id,
            spinner: Some(spinner),
        })
    }

    pub fn domain_id(&self) -> u16 {
        self.domain_id
    }

    /// The node's fully qualified name (`/terramem`).
    pub fn fully_qualified_name(&self) -> String {
        self.node.fully_qualified_name()
    }

    /// A parameter's value as set now (declared at start, or changed with `ros2 param set`).
    pub fn parameter(&self, name: &str) -> Option<ParameterValue> {
        self.node.get_parameter(name)
    }

    fn topic(&self, name: &str, ros_type: &str, qos: Qos) -> Result<rustdds::Topic, RosError> {
        let dds_name = format!("rt{name}");
        self.context
            .domain_participant()
            .create_topic(
                dds_name,
                dds_type_name(ros_type),
                &qos.policies(),
                TopicKind::NoKey,
            )
            .map_err(|e| dds_err(&format!("topic {name}"), e))
    }

    /// Subscribes to `topic` (a ROS name, `/camera/image_raw`) of `ros_type`.
    pub fn reader(&self, topic: &str, ros_type: &str, qos: Qos) -> Result<RawReader, RosError> {
        let t = self.topic(topic, ros_type, qos)?;
        let reader = self
            .subscriber
            .create_simple_datareader_no_key::<Vec<u8>, RawCdr>(&t, Some(qos.policies()))
            .map_err(|e| dds_err(&format!("subscribing to {topic}"), e))?;
        Ok(RawReader {
            topic: topic.to_string(),
            ros_type: ros_type.to_string(),
            reader,
        })
    }

    /// Advertises `topic` of `ros_type`.
    pub fn writer(&self, topic: &str, ros_type: &str, qos: Qos) -> Result<RawWriter, RosError> {
        let t = self.topic(topic, ros_type, qos)?;
        let writer = self
            .publisher
            .create_datawriter_no_key::<Vec<u8>, RawCdr>(&t, Some(qos.policies()))
            .map_err(|e| dds_err(&format!("advertising {topic}"), e))?;
        Ok(RawWriter {
            topic: topic.to_string(),
            writer,
        })
    }

    /// The topics seen on the network now, with their ROS 2 types.
    pub fn discovered_topics(&self) -> Vec<(String, String)> {
        self.context
            .discovered_topics_raw()
            .into_iter()
            .filter_map(|t| {
                let name = t.topic_data.name.strip_prefix("rt")?.to_string();
                Some((name, ros_type_name(&t.topic_data.type_name)?))
            })
            .collect()
    }
}

impl Drop for Participant {
    fn drop(&mut self) {
        self.node.stop_spinner();
        if let Some(h) = self.spinner.take() {
            let _ = h.join();
        }
    }
}

impl RawReader {
    /// The next sample waiting, if any; a sample DDS could not deliver is reported as an
    /// error (the caller counts it and goes on).
    pub fn take(&self) -> Result<Option<RawSample>, String> {
        match self.reader.try_take_one() {
            Ok(Some(change)) => Ok(Some(RawSample {
                received_ns: change.receive_instant.to_ticks_ns(),
                payload: change.sample,
            })),
            Ok(None) => Ok(None),
            Err(e) => Err(e.to_string()),
        }
    }

    /// Registers the reader with a poll, so that a wait wakes when a sample arrives.
    pub fn register(
        &mut self,
        registry: &rustdds::mio1::Registry,
        token: rustdds::mio1::Token,
    ) -> std::io::Result<()> {
        registry.register(&mut self.reader, token, rustdds::mio1::Interest::READABLE)
    }

    /// Clears the reader's wake-up flag (after its samples were taken).
    pub fn drain_notifications(&self) {
        self.reader.drain_read_notifications();
    }
}

impl RawWriter {
    /// Publishes one payload (little-endian CDR with its header, as `log::msg` encodes).
    pub fn write(&self, payload: Vec<u8>) -> Result<(), RosError> {
        self.writer
            .write(payload, None)
            .map_err(|e| dds_err(&format!("publishing on {}", self.topic), e))
    }
}

/// Nanoseconds since the Unix epoch of a DDS timestamp.
trait TicksNs {
    fn to_ticks_ns(self) -> i64;
}

impl TicksNs for rustdds::Timestamp {
    fn to_ticks_ns(self) -> i64 {
        let t = self.to_ticks();
        let secs = (t >> 32) as i64;
        let frac = (t & 0xFFFF_FFFF) as i128;
        secs * 1_000_000_000 + ((frac * 1_000_000_000) >> 32) as i64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type_names_round_trip() {
        assert_eq!(
            dds_type_name("sensor_msgs/msg/Image"),
            "sensor_msgs::msg::dds_::Image_"
        );
        assert_eq!(
            ros_type_name("nav_msgs::msg::dds_::OccupancyGrid_").as_deref(),
            Some("nav_msgs/msg/OccupancyGrid")
        );
        assert_eq!(ros_type_name("DCPSParticipant"), None);
    }

    #[test]
    fn raw_payloads_keep_their_header() {
        use rustdds::no_key::{Decode, SerializerAdapter};
        let payload = crate::log::msg::StringMsg { data: "hi".into() }.encode();
        let body = RawCdr::to_bytes(&payload).unwrap();
        assert_eq!(&body[..], &payload[4..]);
        let back = RawDecoder
            .decode_bytes(&body, RepresentationIdentifier::CDR_LE)
            .unwrap();
        assert_eq!(back, payload);
        // big-endian payloads are not what log::msg writes
        assert!(RawCdr::to_bytes(&vec![0, 0, 0, 0]).is_err());
    }

    #[test]
    fn dds_time_to_ns() {
        let t = rustdds::Timestamp::from_ticks((5u64 << 32) | (1u64 << 31));
        assert_eq!(t.to_ticks_ns(), 5_500_000_000);
    }
}
