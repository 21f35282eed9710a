# Exercises every feature of the generator (test only, never shipped).

# Constants of every kind.
bool FLAG=true
byte B=50
char C=100
int8 I8_MIN=-128
uint64 U64_MAX=18446744073709551615
float32 HALF=0.5
float64 ONE=1
string GREETING="hello # not a comment"

bool b
byte by
char ch
int8 i8v
uint8 u8v
int16 i16v
uint16 u16v
int32 i32v
uint32 u32v
int64 i64v
uint64 u64v
float32 f32v
float64 f64v 3.5 # a default value, ignored
string s
string<=5 bounded_s
Header header
builtin_interfaces/Time t
Empty e
int32 type # a Rust keyword
