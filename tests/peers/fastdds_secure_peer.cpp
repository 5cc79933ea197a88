// A secured DDS peer that is not RustDDS: eProsima Fast DDS (Debian's libfastrtps, built with its
// DDS Security plugins) configured from one enclave folder of an SROS2 keystore written by
// `fmrl security`. It subscribes to one topic with a best-effort reader and prints, as JSON
// lines on stdout, each remote participant's authentication outcome and the serialized payload
// (encapsulation header included, hex) of every sample it takes, until it has --count samples
// and --participants authorized remote participants, or --timeout seconds pass. Exit 0 when it
// got both, 1 otherwise. Handshakes with participants that publish nothing it reads finish on
// their own schedule, hence the second condition.
//
// The type is opaque here: the payload is copied as it arrived and decoded by the caller.

#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/domain/DomainParticipantListener.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/topic/TopicDataType.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>
#include <fastdds/rtps/transport/UDPv4TransportDescriptor.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <vector>

using namespace eprosima::fastdds::dds;
using eprosima::fastrtps::rtps::InstanceHandle_t;
using eprosima::fastrtps::rtps::SerializedPayload_t;

namespace {

// The largest sample fmrl sends to another host fits in one UDP datagram.
constexpr uint32_t kMaxPayload = 65000;

struct Bytes {
    std::vector<unsigned char> data;
};

// A type that keeps the serialized payload as it arrived: the peer needs no generated code.
class OpaqueType : public TopicDataType {
public:
    explicit OpaqueType(const std::string& name)
    {
        setName(name.c_str());
        m_typeSize = kMaxPayload + 4;
        m_isGetKeyDefined = false;
        auto_fill_type_object(false);
        auto_fill_type_information(false);
    }

    bool serialize(void* data, SerializedPayload_t* payload) override
    {
        auto* b = static_cast<Bytes*>(data);
        if (b->data.size() > payload->max_size) {
            return false;
        }
        std::memcpy(payload->data, b->data.data(), b->data.size());
        payload->length = static_cast<uint32_t>(b->data.size());
        return true;
    }

    bool deserialize(SerializedPayload_t* payload, void* data) override
    {
        auto* b = static_cast<Bytes*>(data);
        b->data.assign(payload->data, payload->data + payload->length);
        return true;
    }

    std::function<uint32_t()> getSerializedSizeProvider(void* data) override
    {
        return [data]() { return static_cast<uint32_t>(static_cast<Bytes*>(data)->data.size()); };
    }

    void* createData() override { return new Bytes(); }
    void deleteData(void* data) override { delete static_cast<Bytes*>(data); }
    bool getKey(void*, InstanceHandle_t*, bool) override { return false; }
};

std::mutex out_lock;

void emit(const std::string& line)
{
    std::lock_guard<std::mutex> guard(out_lock);
    std::fputs(line.c_str(), stdout);
    std::fputc('\n', stdout);
    std::fflush(stdout);
}

std::string hex(const std::vector<unsigned char>& bytes)
{
    static const char* digits = "0123456789abcdef";
    std::string s;
    s.reserve(bytes.size() * 2);
    for (unsigned char c : bytes) {
        s.push_back(digits[c >> 4]);
        s.push_back(digits[c & 15]);
    }
    return s;
}

std::string guid_text(const eprosima::fastrtps::rtps::GUID_t& guid)
{
    std::vector<unsigned char> prefix(guid.guidPrefix.value, guid.guidPrefix.value + 12);
    return hex(prefix);
}

class Listener : public DomainParticipantListener {
public:
    std::atomic<int> taken {0};

    // Distinct authorized participants: a handshake may be reported more than once.
    int authorized()
    {
        std::lock_guard<std::mutex> lock(mutex_);
        return static_cast<int>(authorized_.size());
    }

    void onParticipantAuthentication(
        DomainParticipant*, eprosima::fastrtps::rtps::ParticipantAuthenticationInfo&& info) override
    {
        bool ok = info.status ==
            eprosima::fastrtps::rtps::ParticipantAuthenticationInfo::AUTHORIZED_PARTICIPANT;
        if (ok) {
            std::lock_guard<std::mutex> lock(mutex_);
            authorized_.insert(guid_text(info.guid));
        }
        emit(std::string("{\"event\":\"authentication\",\"participant\":\"") +
             guid_text(info.guid) + "\",\"authorized\":" + (ok ? "true" : "false") + "}");
    }

    void on_subscription_matched(DataReader*, const SubscriptionMatchedStatus& status) override
    {
        emit("{\"event\":\"matched\",\"writers\":" + std::to_string(status.current_count) + "}");
    }

    void on_data_available(DataReader* reader) override
    {
        Bytes sample;
        SampleInfo info;
        while (reader->take_next_sample(&sample, &info) == ReturnCode_t::RETCODE_OK) {
            if (!info.valid_data) {
                continue;
            }
            taken++;
            emit("{\"event\":\"sample\",\"writer\":\"" +
                 guid_text(eprosima::fastrtps::rtps::iHandle2GUID(info.publication_handle)) +
                 "\",\"cdr\":\"" + hex(sample.data) + "\"}");
        }
    }

private:
    std::mutex mutex_;
    std::set<std::string> authorized_;
};

void usage()
{
    std::fputs(
        "usage: fastdds_secure_peer --enclave DIR --topic NAME --type NAME [--count N] "
        "[--participants N] [--timeout S]\n  DIR holds identity_ca.cert.pem, cert.pem, key.pem, "
        "permissions_ca.cert.pem, governance.p7s, permissions.p7s (an SROS2 enclave);\n"
        "  the domain is ROS_DOMAIN_ID (0 when unset)\n",
        stderr);
}

} // namespace

int main(int argc, char** argv)
{
    std::string enclave, topic, type;
    int count = 10;
    int participants = 0;
    double timeout = 60;
    for (int i = 1; i < argc; i++) {
        std::string arg = argv[i];
        if (i + 1 >= argc) {
            usage();
            return 2;
        }
        std::string value = argv[++i];
        if (arg == "--enclave") {
            enclave = value;
        } else if (arg == "--topic") {
            topic = value;
        } else if (arg == "--type") {
            type = value;
        } else if (arg == "--count") {
            count = std::atoi(value.c_str());
        } else if (arg == "--participants") {
            participants = std::atoi(value.c_str());
        } else if (arg == "--timeout") {
            timeout = std::atof(value.c_str());
        } else {
            usage();
            return 2;
        }
    }
    if (enclave.empty() || topic.empty() || type.empty() || count <= 0 || participants < 0 || timeout <= 0) {
        usage();
        return 2;
    }
    const char* domain_text = std::getenv("ROS_DOMAIN_ID");
    int domain = domain_text ? std::atoi(domain_text) : 0;

    DomainParticipantQos qos;
    qos.name("fastdds_secure_peer");
    // UDP only: fmrl's nodes have no shared-memory transport.
    qos.transport().use_builtin_transports = false;
    qos.transport().user_transports.push_back(
        std::make_shared<eprosima::fastdds::rtps::UDPv4TransportDescriptor>());
    auto& props = qos.properties().properties();
    // Fast DDS reads file:// URIs of absolute paths.
    char* absolute = realpath(enclave.c_str(), nullptr);
    if (absolute == nullptr) {
        std::fprintf(stderr, "fastdds_secure_peer: no enclave folder %s\n", enclave.c_str());
        return 2;
    }
    const std::string file = std::string("file://") + absolute + "/";
    std::free(absolute);
    const std::string auth = "dds.sec.auth.builtin.PKI-DH.";
    const std::string access = "dds.sec.access.builtin.Access-Permissions.";
    props.emplace_back("dds.sec.auth.plugin", "builtin.PKI-DH");
    props.emplace_back(auth + "identity_ca", file + "identity_ca.cert.pem");
    props.emplace_back(auth + "identity_certificate", file + "cert.pem");
    props.emplace_back(auth + "private_key", file + "key.pem");
    props.emplace_back("dds.sec.access.plugin", "builtin.Access-Permissions");
    props.emplace_back(access + "permissions_ca", file + "permissions_ca.cert.pem");
    props.emplace_back(access + "governance", file + "governance.p7s");
    props.emplace_back(access + "permissions", file + "permissions.p7s");
    props.emplace_back("dds.sec.crypto.plugin", "builtin.AES-GCM-GMAC");

    Listener listener;
    StatusMask mask = StatusMask::data_available() << StatusMask::subscription_matched();
    DomainParticipant* participant =
        DomainParticipantFactory::get_instance()->create_participant(domain, qos, &listener, StatusMask::none());
    if (participant == nullptr) {
        std::fputs("fastdds_secure_peer: the secured participant could not be created (see the "
                   "Fast DDS log above for the file it refused)\n",
                   stderr);
        return 2;
    }
    TypeSupport type_support(new OpaqueType(type));
    type_support.register_type(participant);
    Topic* dds_topic = participant->create_topic(topic, type, TOPIC_QOS_DEFAULT);
    Subscriber* subscriber = participant->create_subscriber(SUBSCRIBER_QOS_DEFAULT);
    DataReaderQos reader_qos = DATAREADER_QOS_DEFAULT;
    reader_qos.reliability().kind = BEST_EFFORT_RELIABILITY_QOS;
    reader_qos.durability().kind = VOLATILE_DURABILITY_QOS;
    DataReader* reader = dds_topic && subscriber
        ? subscriber->create_datareader(dds_topic, reader_qos, &listener, mask)
        : nullptr;
    if (reader == nullptr) {
        std::fprintf(stderr, "fastdds_secure_peer: no reader of %s (refused by its permissions?)\n",
                     topic.c_str());
        return 2;
    }
    emit("{\"event\":\"started\",\"domain\":" + std::to_string(domain) + "}");

    auto deadline = std::chrono::steady_clock::now() +
        std::chrono::milliseconds(static_cast<long long>(timeout * 1000));
    auto satisfied = [&] { return listener.taken >= count && listener.authorized() >= participants; };
    while (!satisfied() && std::chrono::steady_clock::now() < deadline) {
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    bool ok = satisfied();
    int got = listener.taken;
    int authorized = listener.authorized();
    participant->delete_contained_entities();
    DomainParticipantFactory::get_instance()->delete_participant(participant);
    emit("{\"event\":\"done\",\"samples\":" + std::to_string(got) + ",\"authorized\":" +
         std::to_string(authorized) + "}");
    return ok ? 0 : 1;
}
