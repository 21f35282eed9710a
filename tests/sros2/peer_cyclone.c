/* peer_cyclone: a small ROS 2-like peer on Cyclone DDS (C API), for the SROS2 tests.
 *
 *   peer_cyclone ROLE SECONDS [ENCLAVE_DIR]
 *
 * ROLE is feed, listen, listen-inputs or feed-inference (see tests/sros2/README.md);
 * without ENCLAVE_DIR the participant is unsecured, with it the SROS2 enclave folder
 * (identity_ca.cert.pem cert.pem key.pem permissions_ca.cert.pem governance.p7s
 * permissions.p7s) secures it through Cyclone's builtin DDS Security plugins. The domain is
 * ROS_DOMAIN_ID (default 0). The configuration is built here and passed to
 * dds_create_domain (only the loopback interface is used); CYCLONEDDS_URI is not needed.
 *
 * Exit status: 0 done (listen roles: something received), 1 listen roles: nothing
 * received, 2 bad command line or the participant/entities could not be created.
 *
 * The types come from tests/sros2/msg2idl.py + idlc (ROS 2 names pkg::msg::dds_::Name_,
 * final types, so plain XCDR1 CDR on the wire). Peer of peer_fastdds.cpp: same roles, same
 * data, same output lines.
 */
#define _GNU_SOURCE /* asprintf */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <limits.h>
#include "dds/dds.h"
#include "sensor_msgs.h"
#include "xela_server_ros2.h"
#include "tactile_msgs.h"

#define PROG "peer_cyclone"
#define PLUGIN_DIR "/usr/lib/x86_64-linux-gnu/libddsc0debian"
/* Cleartext marker: the JointState header.frame_id (and the TactileInference one) carry
 * this string, so a packet capture of a secured run can be searched for it: with the
 * SROS2 default governance (data ENCRYPT) it must never appear on the wire. */
#define MARKER "TACTILE-PLAINTEXT-MARKER"
#define MATCH_WAIT DDS_SECS(10)
#define N_SENSORS 15
#define N_TAXELS 16
#define N_JOINTS 16

static const char *const enclave_files[] = {
  "identity_ca.cert.pem", "cert.pem", "key.pem",
  "permissions_ca.cert.pem", "governance.p7s", "permissions.p7s"
};

static void die(const char *what, dds_return_t rc) {
  fprintf(stderr, "%s: %s failed: %s\n", PROG, what, dds_strretcode(rc));
  exit(2);
}

/* The domain configuration: loopback only, plus <Security> when an enclave is given. */
static char *make_config(const char *enclave) {
  char *xml = NULL, *sec = NULL;
  if (enclave) {
    if (asprintf(&sec,
      "<Security>"
      "<Authentication>"
      "<Library path=\"" PLUGIN_DIR "/libdds_security_auth.so\" initFunction=\"init_authentication\" finalizeFunction=\"finalize_authentication\"/>"
      "<IdentityCA>file:%s/identity_ca.cert.pem</IdentityCA>"
      "<IdentityCertificate>file:%s/cert.pem</IdentityCertificate>"
      "<PrivateKey>file:%s/key.pem</PrivateKey>"
      "</Authentication>"
      "<AccessControl>"
      "<Library path=\"" PLUGIN_DIR "/libdds_security_ac.so\" initFunction=\"init_access_control\" finalizeFunction=\"finalize_access_control\"/>"
      "<PermissionsCA>file:%s/permissions_ca.cert.pem</PermissionsCA>"
      "<Governance>file:%s/governance.p7s</Governance>"
      "<Permissions>file:%s/permissions.p7s</Permissions>"
      "</AccessControl>"
      "<Cryptographic>"
      "<Library path=\"" PLUGIN_DIR "/libdds_security_crypto.so\" initFunction=\"init_crypto\" finalizeFunction=\"finalize_crypto\"/>"
      "</Cryptographic>"
      "</Security>",
      enclave, enclave, enclave, enclave, enclave, enclave) < 0)
      abort();
  }
  if (asprintf(&xml,
    "<CycloneDDS><Domain id=\"any\">"
    "<General><Interfaces><NetworkInterface name=\"lo\"/></Interfaces></General>"
    "%s</Domain></CycloneDDS>", sec ? sec : "") < 0)
    abort();
  free(sec);
  return xml;  /* freed by the caller */
}

static dds_entity_t make_participant(const char *enclave_arg) {
  char enclave[PATH_MAX];
  const char *e = NULL;
  if (enclave_arg) {
    if (!realpath(enclave_arg, enclave)) {
      fprintf(stderr, "%s: enclave folder %s does not exist\n", PROG, enclave_arg);
      exit(2);
    }
    if (strpbrk(enclave, "<>&\"'")) {
      fprintf(stderr, "%s: enclave path %s has characters that cannot go into the XML config\n", PROG, enclave);
      exit(2);
    }
    for (size_t i = 0; i < sizeof enclave_files / sizeof enclave_files[0]; i++) {
      char f[PATH_MAX + 64];
      snprintf(f, sizeof f, "%s/%s", enclave, enclave_files[i]);
      if (access(f, R_OK) != 0) {
        fprintf(stderr, "%s: enclave %s has no readable %s\n", PROG, enclave, enclave_files[i]);
        exit(2);
      }
    }
    e = enclave;
  }
  const char *d = getenv("ROS_DOMAIN_ID");
  dds_domainid_t domain = (d && *d) ? (dds_domainid_t) strtoul(d, NULL, 10) : 0;
  char *xml = make_config(e);
  dds_entity_t dom = dds_create_domain(domain, xml);
  free(xml);
  if (dom < 0) {
    fprintf(stderr, "%s: cannot create domain %u%s%s: %s\n", PROG, (unsigned) domain,
           e ? " with security, enclave " : "", e ? e : "", dds_strretcode(dom));
    exit(2);
  }
  dds_entity_t pp = dds_create_participant(domain, NULL, NULL);
  if (pp < 0) {
    if (e)
      fprintf(stderr, "%s: cannot create the secured participant (enclave %s, see the security log above): %s\n",
             PROG, e, dds_strretcode(pp));
    else
      fprintf(stderr, "%s: cannot create the participant: %s\n", PROG, dds_strretcode(pp));
    exit(2);
  }
  return pp;
}

static dds_qos_t *reliable_qos(void) {
  dds_qos_t *q = dds_create_qos();
  dds_qset_reliability(q, DDS_RELIABILITY_RELIABLE, DDS_SECS(1));
  dds_qset_history(q, DDS_HISTORY_KEEP_LAST, 10);
  dds_qset_durability(q, DDS_DURABILITY_VOLATILE);
  return q;
}

static dds_entity_t make_writer(dds_entity_t pp, const dds_topic_descriptor_t *desc, const char *name) {
  dds_entity_t tp = dds_create_topic(pp, desc, name, NULL, NULL);
  if (tp < 0) die("create_topic", tp);
  dds_qos_t *q = reliable_qos();
  dds_entity_t wr = dds_create_writer(pp, tp, q, NULL);
  dds_delete_qos(q);
  if (wr < 0) die("create_writer", wr);
  return wr;
}

static dds_entity_t make_reader(dds_entity_t pp, const dds_topic_descriptor_t *desc, const char *name) {
  dds_entity_t tp = dds_create_topic(pp, desc, name, NULL, NULL);
  if (tp < 0) die("create_topic", tp);
  dds_qos_t *q = reliable_qos();
  dds_entity_t rd = dds_create_reader(pp, tp, q, NULL);
  dds_delete_qos(q);
  if (rd < 0) die("create_reader", rd);
  return rd;
}

static uint32_t matched(dds_entity_t wr) {
  dds_publication_matched_status_t st;
  return dds_get_publication_matched_status(wr, &st) == 0 ? st.current_count : 0;
}

/* Wait (at most MATCH_WAIT) until every writer has a reader, then 0.5 s more. */
static void wait_for_readers(const char *role, const dds_entity_t *wrs, const char *const *topics, int n) {
  dds_time_t deadline = dds_time() + MATCH_WAIT;
  for (;;) {
    int all = 1;
    for (int i = 0; i < n; i++) all &= matched(wrs[i]) > 0;
    if (all) break;
    if (dds_time() >= deadline) {
      for (int i = 0; i < n; i++)
        if (matched(wrs[i]) == 0)
          printf("%s: no reader matched %s within %d s, publishing anyway\n", role, topics[i],
                 (int) (MATCH_WAIT / DDS_NSECS_IN_SEC));
      fflush(stdout);
      break;
    }
    dds_sleepfor(DDS_MSECS(20));
  }
  dds_sleepfor(DDS_MSECS(500));
}

static void sleep_until(dds_time_t t) {
  dds_duration_t d = t - dds_time();
  if (d > 0) dds_sleepfor(d);
}

static void set_stamp(builtin_interfaces_msg_dds__Time_ *t, dds_time_t now) {
  t->sec = (int32_t) (now / DDS_NSECS_IN_SEC);
  t->nanosec = (uint32_t) (now % DDS_NSECS_IN_SEC);
}

/* Deterministic ripple in [-20, 20] around 30000 (the same in peer_fastdds.cpp). */
static uint16_t taxel_value(uint32_t n, int pos, int i, int axis) {
  return (uint16_t) (30000 + (int) ((n * 7u + (unsigned) pos * 31u + (unsigned) i * 17u + (unsigned) axis * 11u) % 41u) - 20);
}

static int run_feed(dds_entity_t pp, int secs) {
  const char *topics[2] = { "rt/joint_states", "rt/xServTopic" };
  dds_entity_t wrs[2] = {
    make_writer(pp, &sensor_msgs_msg_dds__JointState__desc, topics[0]),
    make_writer(pp, &xela_server_ros2_msg_dds__SensStream__desc, topics[1]),
  };

  static char names[N_JOINTS][16];
  static char *name_ptrs[N_JOINTS];
  static double positions[N_JOINTS];
  static const int fingers[4] = { 1, 2, 3, 0 };  /* ah_joint10..13, 20..23, 30..33, 00..03 */
  for (int f = 0; f < 4; f++)
    for (int j = 0; j < 4; j++) {
      int k = f * 4 + j;
      snprintf(names[k], sizeof names[k], "ah_joint%d%d", fingers[f], j);
      name_ptrs[k] = names[k];
      positions[k] = 0.1;
    }
  sensor_msgs_msg_dds__JointState_ js;
  memset(&js, 0, sizeof js);
  js.header.frame_id = (char *) MARKER;
  js.name._length = js.name._maximum = N_JOINTS;
  js.name._buffer = name_ptrs;
  js.position._length = js.position._maximum = N_JOINTS;
  js.position._buffer = positions;

  static xela_server_ros2_msg_dds__SensorFull_ sensors[N_SENSORS];
  static xela_server_ros2_msg_dds__Taxel_ taxels[N_SENSORS][N_TAXELS];
  xela_server_ros2_msg_dds__SensStream_ ss;
  memset(&ss, 0, sizeof ss);
  memset(sensors, 0, sizeof sensors);
  ss.sensors._length = ss.sensors._maximum = N_SENSORS;
  ss.sensors._buffer = sensors;
  for (int s = 0; s < N_SENSORS; s++) {
    sensors[s].sensor_pos = (uint8_t) (s + 1);
    sensors[s].model = (char *) (s + 1 < 13 ? "uSPa46" : "uSCu");
    sensors[s].taxels._length = sensors[s].taxels._maximum = N_TAXELS;
    sensors[s].taxels._buffer = taxels[s];
  }

  wait_for_readers("feed", wrs, topics, 2);
  const dds_duration_t period = DDS_MSECS(10);
  dds_time_t t0 = dds_time(), end = t0 + DDS_SECS(secs), next = t0, report = t0 + DDS_SECS(1);
  uint32_t n = 0;
  while (next < end) {
    sleep_until(next);
    set_stamp(&js.header.stamp, dds_time());
    dds_return_t rc = dds_write(wrs[0], &js);
    if (rc < 0) fprintf(stderr, "feed: write joint_states failed: %s\n", dds_strretcode(rc));
    sleep_until(next + DDS_MSECS(3));
    double t = (double) dds_time() / 1e9;
    for (int s = 0; s < N_SENSORS; s++) {
      sensors[s].message = n;
      sensors[s].time = t;
      for (int i = 0; i < N_TAXELS; i++) {
        taxels[s][i].x = taxel_value(n, s + 1, i, 0);
        taxels[s][i].y = taxel_value(n, s + 1, i, 1);
        taxels[s][i].z = taxel_value(n, s + 1, i, 2);
      }
    }
    rc = dds_write(wrs[1], &ss);
    if (rc < 0) fprintf(stderr, "feed: write xServTopic failed: %s\n", dds_strretcode(rc));
    n++;
    next += period;
    if (dds_time() >= report) {
      printf("feed: sent %u matched_joints=%u matched_tactile=%u\n", n, matched(wrs[0]), matched(wrs[1]));
      fflush(stdout);
      report += DDS_SECS(1);
    }
  }
  printf("feed: sent %u matched_joints=%u matched_tactile=%u\n", n, matched(wrs[0]), matched(wrs[1]));
  return 0;
}

static int run_feed_inference(dds_entity_t pp, int secs) {
  const char *topics[1] = { "rt/tactile/inference" };
  dds_entity_t wrs[1] = { make_writer(pp, &tactile_msgs_msg_dds__TactileInference__desc, topics[0]) };
  static char *obj_labels[2] = { "a", "b" };
  static float obj_probs[2] = { 0.25f, 0.75f };
  static char *prop_labels[9] = {
    "heaviness_low", "heaviness_medium", "heaviness_high",
    "softness_low", "softness_medium", "softness_high",
    "slipperiness_low", "slipperiness_medium", "slipperiness_high" };
  static float prop_probs[9] = { 0.1f, 0.7f, 0.2f, 0.6f, 0.3f, 0.1f, 0.2f, 0.2f, 0.9f };
  static char *prop_names[3] = { "heaviness", "softness", "slipperiness" };
  static char *prop_levels[3] = { "medium", "low", "high" };
  static float prop_conf[3] = { 0.7f, 0.6f, 0.9f / 1.3f };
  tactile_msgs_msg_dds__TactileInference_ m;
  memset(&m, 0, sizeof m);
  m.header.frame_id = (char *) MARKER;
  m.layout = "allegro-uskin";
  m.object_model_id = "peer-object-model";
  m.properties_model_id = "peer-properties-model";
#define SEQ(field, arr) (m.field._length = m.field._maximum = sizeof arr / sizeof arr[0], m.field._buffer = arr)
  SEQ(object_labels, obj_labels);
  SEQ(object_probabilities, obj_probs);
  SEQ(property_labels, prop_labels);
  SEQ(property_probabilities, prop_probs);
  SEQ(property_names, prop_names);
  SEQ(property_levels, prop_levels);
  SEQ(property_confidences, prop_conf);
#undef SEQ
  m.object_class = 1;
  m.object_confidence = 0.75f;

  wait_for_readers("feed-inference", wrs, topics, 1);
  dds_time_t t0 = dds_time(), end = t0 + DDS_SECS(secs), next = t0, report = t0 + DDS_SECS(1);
  uint32_t n = 0;
  while (next < end) {
    sleep_until(next);
    set_stamp(&m.header.stamp, dds_time());
    m.receive_to_publish_ns = 1000000u + n;
    dds_return_t rc = dds_write(wrs[0], &m);
    if (rc < 0) fprintf(stderr, "feed-inference: write failed: %s\n", dds_strretcode(rc));
    n++;
    next += DDS_MSECS(100);
    if (dds_time() >= report) {
      printf("feed-inference: sent %u matched=%u\n", n, matched(wrs[0]));
      fflush(stdout);
      report += DDS_SECS(1);
    }
  }
  printf("feed-inference: sent %u matched=%u\n", n, matched(wrs[0]));
  return 0;
}

#define TAKE_MAX 32

static int run_listen(dds_entity_t pp, int secs) {
  dds_entity_t rd = make_reader(pp, &tactile_msgs_msg_dds__TactileInference__desc, "rt/tactile/inference");
  dds_time_t end = dds_time() + DDS_SECS(secs);
  unsigned long n = 0;
  char first_model[128] = "", layout[64] = "";
  unsigned labels = 0;
  int cls = 0;
  unsigned long long latency = 0;
  double age_ms = 0;
  while (dds_time() < end) {
    void *samples[TAKE_MAX] = { NULL };
    dds_sample_info_t si[TAKE_MAX];
    dds_return_t k = dds_take(rd, samples, si, TAKE_MAX, TAKE_MAX);
    for (int i = 0; i < k; i++) {
      if (!si[i].valid_data) continue;
      const tactile_msgs_msg_dds__TactileInference_ *m = samples[i];
      if (n++ == 0) snprintf(first_model, sizeof first_model, "%s", m->object_model_id ? m->object_model_id : "");
      snprintf(layout, sizeof layout, "%s", m->layout ? m->layout : "");
      labels = m->object_labels._length;
      cls = m->object_class;
      latency = (unsigned long long) m->receive_to_publish_ns;
      age_ms = (double) (dds_time() - ((dds_time_t) m->header.stamp.sec * DDS_NSECS_IN_SEC + m->header.stamp.nanosec)) / 1e6;
    }
    if (k > 0) dds_return_loan(rd, samples, k);
    else dds_sleepfor(DDS_MSECS(5));
  }
  printf("listen: received %lu first_object_model_id=\"%s\" layout=\"%s\" object_labels=%u object_class=%d "
         "last_receive_to_publish_ns=%llu last_stamp_age_ms=%.1f\n",
         n, first_model, layout, labels, cls, latency, age_ms);
  return n > 0 ? 0 : 1;
}

static int run_listen_inputs(dds_entity_t pp, int secs) {
  dds_entity_t rt = make_reader(pp, &xela_server_ros2_msg_dds__SensStream__desc, "rt/xServTopic");
  dds_entity_t rj = make_reader(pp, &sensor_msgs_msg_dds__JointState__desc, "rt/joint_states");
  dds_time_t end = dds_time() + DDS_SECS(secs);
  unsigned long nt = 0, nj = 0;
  unsigned sensors = 0, taxels = 0, names = 0;
  char frame_id[64] = "";
  while (dds_time() < end) {
    void *samples[TAKE_MAX] = { NULL };
    dds_sample_info_t si[TAKE_MAX];
    int got = 0;
    dds_return_t k = dds_take(rt, samples, si, TAKE_MAX, TAKE_MAX);
    for (int i = 0; i < k; i++) {
      if (!si[i].valid_data) continue;
      const xela_server_ros2_msg_dds__SensStream_ *m = samples[i];
      nt++;
      sensors = m->sensors._length;
      taxels = sensors ? m->sensors._buffer[0].taxels._length : 0;
    }
    if (k > 0) { dds_return_loan(rt, samples, k); got = 1; }
    memset(samples, 0, sizeof samples);
    k = dds_take(rj, samples, si, TAKE_MAX, TAKE_MAX);
    for (int i = 0; i < k; i++) {
      if (!si[i].valid_data) continue;
      const sensor_msgs_msg_dds__JointState_ *m = samples[i];
      nj++;
      names = m->name._length;
      snprintf(frame_id, sizeof frame_id, "%s", m->header.frame_id ? m->header.frame_id : "");
    }
    if (k > 0) { dds_return_loan(rj, samples, k); got = 1; }
    if (!got) dds_sleepfor(DDS_MSECS(2));
  }
  printf("listen-inputs: received tactile=%lu joints=%lu sensors=%u taxels=%u joint_names=%u frame_id=\"%s\"\n",
         nt, nj, sensors, taxels, names, frame_id);
  return nt > 0 && nj > 0 ? 0 : 1;
}

int main(int argc, char **argv) {
  if (argc < 3 || argc > 4) {
    fprintf(stderr, "usage: %s feed|listen|listen-inputs|feed-inference SECONDS [ENCLAVE_DIR]\n", PROG);
    return 2;
  }
  const char *role = argv[1];
  char *endp;
  long secs = strtol(argv[2], &endp, 10);
  if (*endp || secs <= 0 || secs > 100000) {
    fprintf(stderr, "%s: SECONDS must be a positive integer, not %s\n", PROG, argv[2]);
    return 2;
  }
  int (*run)(dds_entity_t, int);
  if (!strcmp(role, "feed")) run = run_feed;
  else if (!strcmp(role, "listen")) run = run_listen;
  else if (!strcmp(role, "listen-inputs")) run = run_listen_inputs;
  else if (!strcmp(role, "feed-inference")) run = run_feed_inference;
  else {
    fprintf(stderr, "%s: unknown role %s (feed, listen, listen-inputs, feed-inference)\n", PROG, role);
    return 2;
  }
  setvbuf(stdout, NULL, _IOLBF, 0);
  dds_entity_t pp = make_participant(argc > 3 ? argv[3] : NULL);
  int rc = run(pp, (int) secs);
  fflush(stdout);
  dds_delete(DDS_CYCLONEDDS_HANDLE);
  return rc;
}
