// peer_fastdds: a small ROS 2-like peer on Fast DDS 2.9 (C++ DDS API), for the SROS2 tests.
//
//   peer_fastdds ROLE SECONDS [ENCLAVE_DIR]
//
// ROLE is feed, listen, listen-inputs or feed-inference (see tests/sros2/README.md);
// without ENCLAVE_DIR the participant is unsecured, with it the SROS2 enclave folder
// (identity_ca.cert.pem cert.pem key.pem permissions_ca.cert.pem governance.p7s
// permissions.p7s) secures it through the builtin plugins (dds.sec.* participant
// properties, file:// URIs). The domain is ROS_DOMAIN_ID (default 0). Transport: UDPv4 only
// (no shared memory), so the traffic can be captured on the interface.
//
// Exit status: 0 done (listen roles: something received), 1 listen roles: nothing
// received, 2 bad command line or the participant/entities could not be created.
//
// The types come from tests/sros2/msg2idl.py + fastddsgen (plain mode, ROS 2 names
// pkg::msg::dds_::Name_, XCDR1 plain CDR). Peer of peer_cyclone.c: same roles, same data,
// same output lines.
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/log/Log.hpp>
#include <fastdds/rtps/transport/UDPv4TransportDescriptor.h>
#include "sensor_msgsPubSubTypes.h"
#include "xela_server_ros2PubSubTypes.h"
#include "tactile_msgsPubSubTypes.h"
#include <unistd.h>
#include <chrono>
#include <climits>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <thread>
#include <vector>

using namespace eprosima::fastdds::dds;
using Clock = std::chrono::steady_clock;
namespace sm = sensor_msgs::msg::dds_;
namespace xm = xela_server_ros2::msg::dds_;
namespace tm_ = tactile_msgs::msg::dds_;

static const char* const PROG = "peer_fastdds";
// Cleartext marker: the JointState header.frame_id (and the TactileInference one) carry
// this string, so a packet capture of a secured run can be searched for it: with the
// SROS2 default governance (data ENCRYPT) it must never appear on the wire.
static const char* const MARKER = "TACTILE-PLAINTEXT-MARKER";
static const int MATCH_WAIT_S = 10;
static const int N_SENSORS = 15, N_TAXELS = 16;

[[noreturn]] static void fail(const std::string& why) {
  fprintf(stderr, "%s: %s\n", PROG, why.c_str());
  Log::Flush();
  exit(2);
}

static DomainParticipant* make_participant(const char* enclave_arg, const std::string& role) {
  DomainParticipantQos pq;
  pq.name(std::string("peer_fastdds_") + role);
  pq.transport().use_builtin_transports = false;
  pq.transport().user_transports.push_back(std::make_shared<eprosima::fastdds::rtps::UDPv4TransportDescriptor>());
  std::string enclave;
  if (enclave_arg) {
    char buf[PATH_MAX];
    if (!realpath(enclave_arg, buf)) fail(std::string("enclave folder ") + enclave_arg + " does not exist");
    enclave = buf;
    for (const char* f : { "identity_ca.cert.pem", "cert.pem", "key.pem", "permissions_ca.cert.pem",
                           "governance.p7s", "permissions.p7s" })
      if (access((enclave + "/" + f).c_str(), R_OK) != 0)
        fail("enclave " + enclave + " has no readable " + f);
    const std::string e = "file://" + enclave + "/";
    auto& p = pq.properties().properties();
    p.emplace_back("dds.sec.auth.plugin", "builtin.PKI-DH");
    p.emplace_back("dds.sec.auth.builtin.PKI-DH.identity_ca", e + "identity_ca.cert.pem");
    p.emplace_back("dds.sec.auth.builtin.PKI-DH.identity_certificate", e + "cert.pem");
    p.emplace_back("dds.sec.auth.builtin.PKI-DH.private_key", e + "key.pem");
    p.emplace_back("dds.sec.access.plugin", "builtin.Access-Permissions");
    p.emplace_back("dds.sec.access.builtin.Access-Permissions.permissions_ca", e + "permissions_ca.cert.pem");
    p.emplace_back("dds.sec.access.builtin.Access-Permissions.governance", e + "governance.p7s");
    p.emplace_back("dds.sec.access.builtin.Access-Permissions.permissions", e + "permissions.p7s");
    p.emplace_back("dds.sec.crypto.plugin", "builtin.AES-GCM-GMAC");
  }
  const char* d = getenv("ROS_DOMAIN_ID");
  DomainId_t domain = (d && *d) ? static_cast<DomainId_t>(strtoul(d, nullptr, 10)) : 0;
  DomainParticipant* pp = DomainParticipantFactory::get_instance()->create_participant(domain, pq);
  if (!pp) {
    if (enclave_arg)
      fail("cannot create the secured participant (enclave " + enclave + ", see the security log above)");
    fail("cannot create the participant");
  }
  return pp;
}

struct Peer {
  DomainParticipant* pp;
  Publisher* pub = nullptr;
  Subscriber* sub = nullptr;

  Topic* topic(TopicDataType* t, const char* name) {
    TypeSupport ts(t);
    if (ts.register_type(pp) != ReturnCode_t::RETCODE_OK) fail(std::string("register_type failed for ") + name);
    Topic* tp = pp->create_topic(name, ts.get_type_name(), TOPIC_QOS_DEFAULT);
    if (!tp) fail(std::string("create_topic failed for ") + name);
    return tp;
  }
  DataWriter* writer(TopicDataType* t, const char* name) {
    Topic* tp = topic(t, name);
    if (!pub && !(pub = pp->create_publisher(PUBLISHER_QOS_DEFAULT))) fail("create_publisher failed");
    DataWriterQos q = DATAWRITER_QOS_DEFAULT;
    q.reliability().kind = RELIABLE_RELIABILITY_QOS;
    q.history().kind = KEEP_LAST_HISTORY_QOS;
    q.history().depth = 10;
    q.durability().kind = VOLATILE_DURABILITY_QOS;
    DataWriter* w = pub->create_datawriter(tp, q);
    if (!w) fail(std::string("create_datawriter failed for ") + name);
    return w;
  }
  DataReader* reader(TopicDataType* t, const char* name) {
    Topic* tp = topic(t, name);
    if (!sub && !(sub = pp->create_subscriber(SUBSCRIBER_QOS_DEFAULT))) fail("create_subscriber failed");
    DataReaderQos q = DATAREADER_QOS_DEFAULT;
    q.reliability().kind = RELIABLE_RELIABILITY_QOS;
    q.history().kind = KEEP_LAST_HISTORY_QOS;
    q.history().depth = 10;
    q.durability().kind = VOLATILE_DURABILITY_QOS;
    DataReader* r = sub->create_datareader(tp, q);
    if (!r) fail(std::string("create_datareader failed for ") + name);
    return r;
  }
};

static int matched(DataWriter* w) {
  PublicationMatchedStatus st;
  return w->get_publication_matched_status(st) == ReturnCode_t::RETCODE_OK ? st.current_count : 0;
}

// Wait (at most MATCH_WAIT_S) until every writer has a reader, then 0.5 s more.
static void wait_for_readers(const char* role, const std::vector<std::pair<DataWriter*, const char*>>& ws) {
  auto deadline = Clock::now() + std::chrono::seconds(MATCH_WAIT_S);
  for (;;) {
    bool all = true;
    for (auto& w : ws) all = all && matched(w.first) > 0;
    if (all) break;
    if (Clock::now() >= deadline) {
      for (auto& w : ws)
        if (matched(w.first) == 0)
          printf("%s: no reader matched %s within %d s, publishing anyway\n", role, w.second, MATCH_WAIT_S);
      fflush(stdout);
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
}

static int64_t wall_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
      std::chrono::system_clock::now().time_since_epoch()).count();
}

static void set_stamp(std_msgs::msg::dds_::Header_& h, int64_t ns) {
  h.stamp().sec(static_cast<int32_t>(ns / 1000000000));
  h.stamp().nanosec(static_cast<uint32_t>(ns % 1000000000));
}

// Deterministic ripple in [-20, 20] around 30000 (the same in peer_cyclone.c).
static uint16_t taxel_value(uint32_t n, int pos, int i, int axis) {
  return static_cast<uint16_t>(30000 + static_cast<int>((n * 7u + static_cast<unsigned>(pos) * 31u +
                                                         static_cast<unsigned>(i) * 17u +
                                                         static_cast<unsigned>(axis) * 11u) % 41u) - 20);
}

static int run_feed(Peer& p, int secs) {
  DataWriter* wj = p.writer(new sm::JointState_PubSubType(), "rt/joint_states");
  DataWriter* wt = p.writer(new xm::SensStream_PubSubType(), "rt/xServTopic");

  sm::JointState_ js;
  js.header().frame_id(MARKER);
  for (int f : { 1, 2, 3, 0 })  // ah_joint10..13, 20..23, 30..33, 00..03
    for (int j = 0; j < 4; j++) js.name().push_back("ah_joint" + std::to_string(f) + std::to_string(j));
  js.position().assign(js.name().size(), 0.1);

  xm::SensStream_ ss;
  ss.sensors().resize(N_SENSORS);
  for (int s = 0; s < N_SENSORS; s++) {
    ss.sensors()[s].sensor_pos(static_cast<uint8_t>(s + 1));
    ss.sensors()[s].model(s + 1 < 13 ? "uSPa46" : "uSCu");
    ss.sensors()[s].taxels().resize(N_TAXELS);
  }

  wait_for_readers("feed", { { wj, "rt/joint_states" }, { wt, "rt/xServTopic" } });
  const auto period = std::chrono::milliseconds(10);
  auto t0 = Clock::now(), end = t0 + std::chrono::seconds(secs), next = t0, report = t0 + std::chrono::seconds(1);
  uint32_t n = 0;
  while (next < end) {
    std::this_thread::sleep_until(next);
    set_stamp(js.header(), wall_ns());
    if (!wj->write(&js)) fprintf(stderr, "feed: write joint_states failed\n");
    std::this_thread::sleep_until(next + std::chrono::milliseconds(3));
    double t = static_cast<double>(wall_ns()) / 1e9;
    for (int s = 0; s < N_SENSORS; s++) {
      auto& sf = ss.sensors()[s];
      sf.message(n);
      sf.time(t);
      for (int i = 0; i < N_TAXELS; i++) {
        sf.taxels()[i].x(taxel_value(n, s + 1, i, 0));
        sf.taxels()[i].y(taxel_value(n, s + 1, i, 1));
        sf.taxels()[i].z(taxel_value(n, s + 1, i, 2));
      }
    }
    if (!wt->write(&ss)) fprintf(stderr, "feed: write xServTopic failed\n");
    n++;
    next += period;
    if (Clock::now() >= report) {
      printf("feed: sent %u matched_joints=%d matched_tactile=%d\n", n, matched(wj), matched(wt));
      fflush(stdout);
      report += std::chrono::seconds(1);
    }
  }
  printf("feed: sent %u matched_joints=%d matched_tactile=%d\n", n, matched(wj), matched(wt));
  return 0;
}

static int run_feed_inference(Peer& p, int secs) {
  DataWriter* w = p.writer(new tm_::TactileInference_PubSubType(), "rt/tactile/inference");
  tm_::TactileInference_ m;
  m.header().frame_id(MARKER);
  m.layout("allegro-uskin");
  m.object_model_id("peer-object-model");
  m.properties_model_id("peer-properties-model");
  m.object_labels({ "a", "b" });
  m.object_probabilities({ 0.25f, 0.75f });
  m.object_class(1);
  m.object_confidence(0.75f);
  m.property_labels({ "heaviness_low", "heaviness_medium", "heaviness_high", "softness_low", "softness_medium",
                      "softness_high", "slipperiness_low", "slipperiness_medium", "slipperiness_high" });
  m.property_probabilities({ 0.1f, 0.7f, 0.2f, 0.6f, 0.3f, 0.1f, 0.2f, 0.2f, 0.9f });
  m.property_names({ "heaviness", "softness", "slipperiness" });
  m.property_levels({ "medium", "low", "high" });
  m.property_confidences({ 0.7f, 0.6f, 0.9f / 1.3f });

  wait_for_readers("feed-inference", { { w, "rt/tactile/inference" } });
  auto t0 = Clock::now(), end = t0 + std::chrono::seconds(secs), next = t0, report = t0 + std::chrono::seconds(1);
  uint32_t n = 0;
  while (next < end) {
    std::this_thread::sleep_until(next);
    set_stamp(m.header(), wall_ns());
    m.receive_to_publish_ns(1000000u + n);
    if (!w->write(&m)) fprintf(stderr, "feed-inference: write failed\n");
    n++;
    next += std::chrono::milliseconds(100);
    if (Clock::now() >= report) {
      printf("feed-inference: sent %u matched=%d\n", n, matched(w));
      fflush(stdout);
      report += std::chrono::seconds(1);
    }
  }
  printf("feed-inference: sent %u matched=%d\n", n, matched(w));
  return 0;
}

static int run_listen(Peer& p, int secs) {
  DataReader* r = p.reader(new tm_::TactileInference_PubSubType(), "rt/tactile/inference");
  auto end = Clock::now() + std::chrono::seconds(secs);
  unsigned long n = 0;
  std::string first_model, layout;
  size_t labels = 0;
  int cls = 0;
  unsigned long long latency = 0;
  double age_ms = 0;
  while (Clock::now() < end) {
    tm_::TactileInference_ m;
    SampleInfo si;
    bool got = false;
    while (r->take_next_sample(&m, &si) == ReturnCode_t::RETCODE_OK) {
      got = true;
      if (!si.valid_data) continue;
      if (n++ == 0) first_model = m.object_model_id();
      layout = m.layout();
      labels = m.object_labels().size();
      cls = m.object_class();
      latency = m.receive_to_publish_ns();
      age_ms = static_cast<double>(wall_ns() - (static_cast<int64_t>(m.header().stamp().sec()) * 1000000000 +
                                                m.header().stamp().nanosec())) / 1e6;
    }
    if (!got) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  printf("listen: received %lu first_object_model_id=\"%s\" layout=\"%s\" object_labels=%zu object_class=%d "
         "last_receive_to_publish_ns=%llu last_stamp_age_ms=%.1f\n",
         n, first_model.c_str(), layout.c_str(), labels, cls, latency, age_ms);
  return n > 0 ? 0 : 1;
}

static int run_listen_inputs(Peer& p, int secs) {
  DataReader* rt = p.reader(new xm::SensStream_PubSubType(), "rt/xServTopic");
  DataReader* rj = p.reader(new sm::JointState_PubSubType(), "rt/joint_states");
  auto end = Clock::now() + std::chrono::seconds(secs);
  unsigned long nt = 0, nj = 0;
  size_t sensors = 0, taxels = 0, names = 0;
  std::string frame_id;
  while (Clock::now() < end) {
    bool got = false;
    xm::SensStream_ ss;
    sm::JointState_ js;
    SampleInfo si;
    while (rt->take_next_sample(&ss, &si) == ReturnCode_t::RETCODE_OK) {
      got = true;
      if (!si.valid_data) continue;
      nt++;
      sensors = ss.sensors().size();
      taxels = sensors ? ss.sensors()[0].taxels().size() : 0;
    }
    while (rj->take_next_sample(&js, &si) == ReturnCode_t::RETCODE_OK) {
      got = true;
      if (!si.valid_data) continue;
      nj++;
      names = js.name().size();
      frame_id = js.header().frame_id();
    }
    if (!got) std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  printf("listen-inputs: received tactile=%lu joints=%lu sensors=%zu taxels=%zu joint_names=%zu frame_id=\"%s\"\n",
         nt, nj, sensors, taxels, names, frame_id.c_str());
  return nt > 0 && nj > 0 ? 0 : 1;
}

int main(int argc, char** argv) {
  if (argc < 3 || argc > 4) {
    fprintf(stderr, "usage: %s feed|listen|listen-inputs|feed-inference SECONDS [ENCLAVE_DIR]\n", PROG);
    return 2;
  }
  const std::string role = argv[1];
  char* endp;
  long secs = strtol(argv[2], &endp, 10);
  if (*endp || secs <= 0 || secs > 100000) {
    fprintf(stderr, "%s: SECONDS must be a positive integer, not %s\n", PROG, argv[2]);
    return 2;
  }
  int (*run)(Peer&, int);
  if (role == "feed") run = run_feed;
  else if (role == "listen") run = run_listen;
  else if (role == "listen-inputs") run = run_listen_inputs;
  else if (role == "feed-inference") run = run_feed_inference;
  else {
    fprintf(stderr, "%s: unknown role %s (feed, listen, listen-inputs, feed-inference)\n", PROG, role.c_str());
    return 2;
  }
  setvbuf(stdout, nullptr, _IOLBF, 0);
  Peer p{ make_participant(argc > 3 ? argv[3] : nullptr, role) };
  int rc = run(p, static_cast<int>(secs));
  fflush(stdout);
  p.pp->delete_contained_entities();
  DomainParticipantFactory::get_instance()->delete_participant(p.pp);
  Log::Flush();
  return rc;
}
